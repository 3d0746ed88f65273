"""The scene format: one YAML file is one experiment.

Every field carries its unit in its name (``_m``, ``_s``, ``_mps``, ``_deg``, ...) and a
description with its default; ``mavsim scene show FILE`` prints the fully resolved scene.
Unknown keys are rejected so that a typo never silently falls back to a default.
Later subsystems (channel, optimizers, policies) add their own sections here.
"""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from mavsim.scene.budget import check_world_size
from mavsim.scene.names import POLICIES

PositiveFloat = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegFloat = Annotated[float, Field(ge=0, allow_inf_nan=False)]
Fraction = Annotated[float, Field(ge=0, le=1, allow_inf_nan=False)]


class _Section(BaseModel):
    """Base of every scene section: strict keys, immutable, finite numbers."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False, strict=True)


class Road(_Section):
    """Road geometry. Positions along the road are arc lengths ``s`` in metres."""

    kind: Literal["straight", "curved", "winding"] = Field(
        "straight",
        description="straight; curved (one bend of radius curve_radius_m starting at "
        "curve_start_m); winding (alternating bends, radius curve_radius_m, "
        "each bend_length_m long). Default straight.",
    )
    lanes: int = Field(3, ge=1, le=8, description="Number of lanes, all one direction. Default 3.")
    lane_width_m: float = Field(3.5, ge=2.0, le=6.0, description="Lane width in m. Default 3.5.")
    length_m: float = Field(
        3000.0, ge=200.0, le=50_000.0, description="Road length in m. Default 3000."
    )
    shoulder_width_m: float = Field(
        2.5, ge=0.0, le=10.0, description="Paved shoulder on each side in m. Default 2.5."
    )
    curve_radius_m: float = Field(
        250.0,
        ge=30.0,
        le=100_000.0,
        description="Bend radius in m (curved, winding). Default 250.",
    )
    curve_start_m: float = Field(
        300.0,
        ge=0.0,
        description="Arc length where the bend starts, in m (curved, winding). Default 300.",
    )
    bend_length_m: float = Field(
        250.0,
        ge=10.0,
        description="Arc length of each bend in m (curved: the single bend; "
        "winding: each alternating bend). Default 250.",
    )
    curve_direction: Literal["left", "right"] = Field(
        "left", description="Direction of the first bend. Default left."
    )


class SpeedDistribution(_Section):
    """Truncated Gaussian speed N(mean, std^2) restricted to [min, max], in m/s."""

    mean_mps: NonNegFloat = Field(27.0, description="Mean in m/s. Default 27.")
    std_mps: NonNegFloat = Field(3.0, description="Standard deviation in m/s. Default 3.")
    min_mps: NonNegFloat = Field(20.0, description="Lower bound in m/s. Default 20.")
    max_mps: NonNegFloat = Field(33.0, description="Upper bound in m/s. Default 33.")

    @model_validator(mode="after")
    def _bounds(self) -> SpeedDistribution:
        if self.min_mps > self.max_mps:
            raise ValueError(f"min_mps ({self.min_mps}) must be <= max_mps ({self.max_mps})")
        return self


class VehicleType(_Section):
    """Size and share of one vehicle type."""

    share: Fraction = Field(description="Fraction of vehicles of this type (0..1).")
    length_m: PositiveFloat = Field(description="Length in m.")
    width_m: PositiveFloat = Field(description="Width in m.")
    height_m: PositiveFloat = Field(description="Height in m.")


def _default_types() -> dict[str, VehicleType]:
    return {
        "car": VehicleType(share=0.65, length_m=4.5, width_m=1.8, height_m=1.5),
        "van": VehicleType(share=0.2, length_m=5.5, width_m=2.0, height_m=2.3),
        "truck": VehicleType(share=0.15, length_m=12.0, width_m=2.5, height_m=3.6),
    }


VehicleKind = Literal["car", "van", "truck"]
MAX_EXPLICIT = 64  # hand-placed vehicles or pedestrians in one scene
PLACEMENT_GAP_M = 1.0  # free road required between two hand-placed vehicles of one lane
INCIDENT_SPACING_M = 7.0  # centre spacing of the stopped vehicles of one incident


class PlacedVehicle(_Section):
    """One vehicle placed by hand (``traffic.explicit``), at constant speed in its lane."""

    ahead_m: float = Field(
        ge=-10_000.0,
        le=50_000.0,
        description="Arc length of its centre ahead of the ego's start in m (negative: behind).",
    )
    lane: int = Field(0, ge=0, description="Lane index, 0 = rightmost. Default 0.")
    type: VehicleKind = Field("car", description="Vehicle type. Default car.")
    speed_mps: NonNegFloat = Field(25.0, le=70.0, description="Speed in m/s. Default 25.")
    volunteer: bool = Field(
        True,
        description="Answers the ego's requests: the volunteers are the volunteer vehicles "
        "ahead of the ego, nearest first (vehicle_1 the nearest); false: traffic only (an "
        "occluding truck). Default true.",
    )


class Traffic(_Section):
    """Traffic by the paper's model: a Poisson point process per lane and truncated-Gaussian
    speeds; constant velocity and lane following over the CP interval."""

    density_per_km_per_lane: PositiveFloat = Field(
        20.0, le=200.0, description="PPP density rho in vehicles per km per lane. Default 20."
    )
    interval_m: tuple[float, float] = Field(
        (-150.0, 900.0),
        strict=False,
        description="Interval [a, b] of the PPP, in m of arc length relative to the ego's "
        "start. Extended forward when fewer than cp.volunteers vehicles lie ahead of the "
        "ego. Default [-150, 900].",
    )
    min_gap_m: NonNegFloat = Field(
        10.0,
        description="Hard-core gap between vehicle centres in one lane, in m. 0 gives the "
        "pure PPP (exponential gaps of rate rho, which may overlap vehicles); > 0 draws "
        "gaps min_gap + Exp with the mean kept at 1/rho. Default 10.",
    )
    speed: SpeedDistribution = Field(default_factory=SpeedDistribution)
    types: dict[Literal["car", "van", "truck"], VehicleType] = Field(
        default_factory=_default_types,
        description="Vehicle types with share and size. Default car 0.65, van 0.2, truck 0.15.",
    )
    explicit: list[PlacedVehicle] | None = Field(
        None,
        max_length=MAX_EXPLICIT,
        description="Vehicles placed by hand; when given they replace the PPP traffic (the "
        "ego plus exactly these, no jitter; cp.volunteers must not exceed the volunteer "
        "vehicles ahead). Default null: PPP traffic.",
    )

    @model_validator(mode="after")
    def _check(self) -> Traffic:
        a, b = self.interval_m
        if not (math.isfinite(a) and math.isfinite(b)) or a >= b:
            raise ValueError(f"interval_m must be finite with a < b, got [{a}, {b}]")
        if not self.types:
            raise ValueError("types must name at least one of car, van, truck")
        total = sum(t.share for t in self.types.values())
        if total <= 0:
            raise ValueError("types shares must sum to more than 0")
        if self.min_gap_m >= 1000.0 / self.density_per_km_per_lane:
            raise ValueError(
                f"min_gap_m ({self.min_gap_m}) must be below the mean gap 1/rho "
                f"({1000.0 / self.density_per_km_per_lane:.1f} m)"
            )
        return self


class Ego(_Section):
    """The ego vehicle: the one that asks for help."""

    lane: int = Field(1, ge=0, description="Lane index, 0 = rightmost. Default 1.")
    speed_mps: NonNegFloat = Field(25.0, le=70.0, description="Speed in m/s. Default 25.")
    start_m: NonNegFloat = Field(
        200.0, description="Arc length of the ego's start in m. Default 200."
    )
    type: Literal["car", "van", "truck"] = Field("car", description="Vehicle type. Default car.")


class Placement(_Section):
    """Shares of pedestrian placements (normalised to sum to 1)."""

    roadside: Fraction = Field(0.4, description="Beyond the shoulder. Default 0.4.")
    shoulder: Fraction = Field(0.4, description="On the paved shoulder. Default 0.4.")
    crossing: Fraction = Field(0.2, description="On the carriageway, crossing. Default 0.2.")

    @model_validator(mode="after")
    def _positive(self) -> Placement:
        if self.roadside + self.shoulder + self.crossing <= 0:
            raise ValueError("placement shares must sum to more than 0")
        return self


class PlacedPedestrian(_Section):
    """One pedestrian placed by hand (``pedestrians.explicit``)."""

    ahead_m: float = Field(
        ge=-10_000.0, le=50_000.0, description="Arc length ahead of the ego's start in m."
    )
    side: Literal["right", "left"] = Field("right", description="Road side. Default right.")
    offset_m: float = Field(
        1.0,
        ge=-30.0,
        le=30.0,
        description="Lateral distance beyond the carriageway edge on that side in m (0 to "
        "road.shoulder_width_m: on the shoulder; more: roadside; negative: on the "
        "carriageway). Default 1.",
    )
    height_m: float = Field(1.75, ge=0.5, le=2.5, description="Height in m. Default 1.75.")
    crossing_mps: float = Field(
        0.0,
        ge=-3.0,
        le=3.0,
        description="Walking speed across the road in m/s (positive: towards the left "
        "side); 0 stands still. Default 0.",
    )


class Pedestrians(_Section):
    """Pedestrians: the objects to detect."""

    count: int | None = Field(
        12,
        ge=0,
        le=500,
        description="Number of pedestrians; null to use density_per_km. Default 12.",
    )
    density_per_km: NonNegFloat | None = Field(
        None,
        le=2000.0,
        description="Poisson density in pedestrians per km of road over "
        "interval_m, used when count is null. Default null.",
    )
    interval_m: tuple[float, float] = Field(
        (15.0, 250.0),
        strict=False,
        description="Interval of arc length ahead of the ego's start where pedestrians "
        "stand, in m. Default [15, 250].",
    )
    placement: Placement = Field(default_factory=Placement)
    walking_speed_mps: tuple[float, float] = Field(
        (0.8, 1.8),
        strict=False,
        description="Walking speed range [min, max] in m/s (uniform). Default [0.8, 1.8].",
    )
    height_m: tuple[float, float] = Field(
        (1.5, 1.95),
        strict=False,
        description="Height range [min, max] in m (uniform). Default [1.5, 1.95].",
    )
    walking_share: Fraction = Field(
        0.6, description="Fraction walking (the rest stand). Default 0.6."
    )
    explicit: list[PlacedPedestrian] | None = Field(
        None,
        max_length=MAX_EXPLICIT,
        description="Pedestrians placed by hand; when given they replace the random ones "
        "(count and density are then ignored; incidents still bring theirs). Default null.",
    )

    @model_validator(mode="before")
    @classmethod
    def _density_replaces_count(cls, data: Any) -> Any:
        if (
            isinstance(data, dict)
            and data.get("density_per_km") is not None
            and "count" not in data
        ):
            data = {**data, "count": None}
        return data

    @model_validator(mode="after")
    def _check(self) -> Pedestrians:
        if self.count is None and self.density_per_km is None:
            raise ValueError("give count or density_per_km")
        if self.count is not None and self.density_per_km is not None:
            raise ValueError("give count or density_per_km, not both (set count: null)")
        for name in ("interval_m", "walking_speed_mps", "height_m"):
            lo, hi = getattr(self, name)
            if lo > hi:
                raise ValueError(f"{name} must be [min, max] with min <= max, got [{lo}, {hi}]")
        if self.walking_speed_mps[0] < 0:
            raise ValueError("walking_speed_mps must be >= 0")
        if not 0.5 <= self.height_m[0] <= self.height_m[1] <= 2.5:
            raise ValueError("height_m must lie within [0.5, 2.5] m")
        return self


class Distractors(_Section):
    """Roadside objects that a detector must not mistake for people."""

    density_per_km: NonNegFloat = Field(
        60.0, le=2000.0, description="Poles, signs and trees per km, both sides. Default 60."
    )
    tree_share: Fraction = Field(0.4, description="Fraction of trees. Default 0.4.")
    sign_share: Fraction = Field(0.3, description="Fraction of signs (rest: poles). Default 0.3.")


class Incident(_Section):
    """A stopped-vehicle scene (an accident) with people around it."""

    at_m: NonNegFloat = Field(description="Arc length ahead of the ego's start, in m.")
    lane: int = Field(0, ge=0, description="Lane of the stopped vehicles. Default 0.")
    vehicles: int = Field(2, ge=1, le=6, description="Stopped vehicles. Default 2.")
    pedestrians: int = Field(3, ge=0, le=20, description="People standing around. Default 3.")


class Weather(_Section):
    """Fog by the atmospheric scattering model I = J t + A (1 - t), t = exp(-beta d)."""

    fog_mor_m: PositiveFloat | None = Field(
        80.0,
        description="Meteorological optical range in m; null for clear weather. "
        "Default 80 (dense fog).",
    )
    contrast_threshold: float = Field(
        0.05,
        gt=0,
        lt=1,
        description="Contrast threshold defining the MOR: "
        "beta = -ln(threshold) / MOR (0.05 gives 2.996 / MOR, the WMO definition). "
        "Default 0.05.",
    )
    airlight: Fraction = Field(
        0.8, description="Fog brightness A as a fraction of full white. Default 0.8."
    )
    daylight: float = Field(
        1.0,
        ge=0.05,
        le=1.5,
        description="Scene illumination factor on surface colours. Default 1.0.",
    )

    @property
    def beta_per_m(self) -> float:
        """Extinction coefficient beta in 1/m (0 in clear weather)."""
        if self.fog_mor_m is None:
            return 0.0
        return -math.log(self.contrast_threshold) / self.fog_mor_m


class Camera(_Section):
    """Forward camera on every vehicle. The paper's motion-blur constants e, r, u, z, Q, phi
    live here: blur length L = v e (r cos phi - u Q sin phi) / (v e u sin phi + z u) pixels,
    which is v e r / (z u) at phi = 0."""

    width_px: int = Field(320, ge=16, le=4096, description="Image width in px. Default 320.")
    height_px: int = Field(192, ge=16, le=4096, description="Image height in px. Default 192.")
    focal_length_mm: PositiveFloat = Field(
        3.6, le=1000.0, description="Focal length r in mm. Default 3.6."
    )
    pixel_size_um: float = Field(
        13.0,
        ge=0.1,
        le=1000.0,
        description="Pixel size u in micrometres (binned sensor). Default 13, which "
        "with r = 3.6 mm gives f = 277 px and a 60 degree horizontal field of view at 320 px.",
    )
    exposure_s: NonNegFloat = Field(
        0.005, le=0.5, description="Exposure time e in s. Default 0.005."
    )
    mount_height_m: float = Field(
        1.4, gt=0.2, le=5.0, description="Camera height above the road in m. Default 1.4."
    )
    pitch_deg: float = Field(
        2.0, ge=-30, le=30, description="Downward pitch in degrees. Default 2."
    )
    blur_object_distance_m: PositiveFloat = Field(
        10.0,
        le=10_000.0,
        description="z: perpendicular distance from the moving object to the pinhole "
        "used by the blur model, in m. Default 10.",
    )
    blur_start_px: NonNegFloat = Field(
        0.0,
        le=100_000.0,
        description="Q: start position of the object in the image in px. Default 0.",
    )
    blur_angle_deg: float = Field(
        0.0,
        ge=0,
        lt=90,
        description="phi: angle between motion and image plane in degrees. Default 0.",
    )
    noise_std_dn: NonNegFloat = Field(
        2.0,
        le=50.0,
        description="Gaussian sensor noise std in digital numbers. Default 2.",
    )
    max_range_m: PositiveFloat = Field(
        400.0,
        le=5000.0,
        description="Objects beyond this distance are not drawn, in m. Default 400.",
    )

    @property
    def focal_px(self) -> float:
        """Focal length in pixels, r / u."""
        return self.focal_length_mm * 1e-3 / (self.pixel_size_um * 1e-6)


class CooperativePerception(_Section):
    """The cooperative-perception session."""

    volunteers: int = Field(10, ge=1, le=64, description="N volunteers. Default 10.")
    select: int = Field(
        3,
        ge=1,
        description="M helpers to select (at least 1; policy ego-only never asks). Default 3.",
    )
    interval_s: PositiveFloat = Field(2.0, le=120.0, description="CP interval T in s. Default 2.")
    dt_s: PositiveFloat = Field(0.1, le=10.0, description="Time step dt in s. Default 0.1.")

    @model_validator(mode="after")
    def _check(self) -> CooperativePerception:
        if self.select > self.volunteers:
            raise ValueError(
                f"select (M = {self.select}) must be <= volunteers (N = {self.volunteers})"
            )
        if self.dt_s > self.interval_s:
            raise ValueError(f"dt_s ({self.dt_s}) must be <= interval_s ({self.interval_s})")
        return self


AGENT_PATTERN = r"^(\*|ego|vehicle_[1-9][0-9]?)$"
FORCED_CAUSES = ("half_duplex", "sensing", "propagation", "collision")


class ForcedDrop(_Section):
    """Packets from ``sender`` to ``receiver`` lost to ``cause`` with ``probability`` (on an
    independent seeded draw, before the link model's own losses)."""

    cause: Literal["half_duplex", "sensing", "propagation", "collision"] = Field(
        description="The cause the drops are recorded with."
    )
    sender: str = Field("*", pattern=AGENT_PATTERN, description="Agent id or * (any). Default *.")
    receiver: str = Field("*", pattern=AGENT_PATTERN, description="Agent id or * (any). Default *.")
    probability: Fraction = Field(1.0, description="Share of packets forced lost. Default 1.")


class FixedDelay(_Section):
    """Messages from ``sender`` to ``receiver`` reach it ``steps`` steps later than the
    lockstep radio would deliver them."""

    steps: int = Field(ge=1, le=100, description="Extra delay in steps of cp.dt_s.")
    sender: str = Field("*", pattern=AGENT_PATTERN, description="Agent id or * (any). Default *.")
    receiver: str = Field("*", pattern=AGENT_PATTERN, description="Agent id or * (any). Default *.")


class RadioFaults(_Section):
    """Injected radio faults, for tests and what-if runs (``mavsim.testing`` fixtures)."""

    dead: list[Annotated[str, Field(pattern=AGENT_PATTERN)]] = Field(
        default_factory=list,
        max_length=65,
        description="Agents whose radio is dead: every packet they send or should receive is "
        "lost with cause dead_radio. Default none.",
    )
    drops: list[ForcedDrop] = Field(
        default_factory=list, max_length=64, description="Forced packet drops. Default none."
    )
    delays: list[FixedDelay] = Field(
        default_factory=list, max_length=64, description="Fixed extra delays. Default none."
    )

    @property
    def any(self) -> bool:
        """True when some fault is configured."""
        return bool(self.dead or self.drops or self.delays)


class Radio(_Section):
    """The C-V2X sidelink between agents (transport/cv2x) and the ego's resource budget."""

    combination: Literal["independent", "paper"] = Field(
        "independent",
        description="How per-cause errors combine into the PDR: independent "
        "(prod(1 - delta_k), half-duplex, sensing, propagation, collision) or paper "
        "(delta_COL * delta_SEN). Default independent.",
    )
    collision_model: Literal["paper", "gonzalez_martin"] = Field(
        "gonzalez_martin",
        description="Collision term: paper (1 - (1 - 1/w_T)^(M-1)) or gonzalez_martin "
        "(SPS, distance dependent). Default gonzalez_martin.",
    )
    pathloss_model: Literal["winner_b1", "generic"] = Field(
        "winner_b1", description="Path loss: winner_b1 or generic (10 gamma log10 d + L0)."
    )
    ideal: bool = Field(
        False, description="Perfect communication: no packet is ever lost. Default false."
    )
    control_power_dbm: float = Field(
        23.0, ge=-30.0, le=33.0, description="Power of control messages in dBm. Default 23."
    )
    control_rbs: int = Field(
        10, ge=1, le=100, description="Resource blocks of control messages. Default 10."
    )
    total_rbs: int = Field(
        50, ge=1, le=500, description="w_T: resource blocks the ego shares out. Default 50."
    )
    total_power_mw: PositiveFloat = Field(
        600.0, le=10_000.0, description="P_T: total helper power budget in mW. Default 600."
    )
    p_min_dbm: float = Field(0.0, ge=-30.0, le=33.0, description="Helper power floor, dBm.")
    p_max_dbm: float = Field(23.0, ge=-30.0, le=33.0, description="Helper power cap, dBm.")
    min_rbs: int = Field(1, ge=0, le=100, description="w_min: blocks per helper. Default 1.")
    allocation: Literal["payload", "paper", "exact", "uniform", "random"] = Field(
        "payload",
        description="Allocation: payload (each helper's floors of blocks and power from its "
        "payload at delivery_target, fewer helpers when they do not fit, then the paper's "
        "objective by the exact solver), or a pure solver: paper (Dinkelbach + Frank-Wolfe), "
        "exact, uniform, random. Default payload.",
    )
    delivery_target: float = Field(
        0.9,
        gt=0.0,
        lt=1.0,
        description="Probability each granted message must arrive whole (payload). Default 0.9.",
    )
    jpeg_quality: int = Field(
        70, ge=10, le=100, description="JPEG quality of shared frames. Default 70."
    )
    faults: RadioFaults = Field(default_factory=RadioFaults)

    @model_validator(mode="after")
    def _check(self) -> Radio:
        if self.p_min_dbm > self.p_max_dbm:
            raise ValueError(
                f"p_min_dbm ({self.p_min_dbm}) must be <= p_max_dbm ({self.p_max_dbm})"
            )
        return self


def _dbm_to_mw(power_dbm: float) -> float:
    """transport.units.dbm_to_mw for one float (tested equal): the scene layer stays free of
    numpy and transport, so ``mavsim scene validate`` starts light."""
    return 10.0 ** (power_dbm / 10.0)


REGISTERED_NAME = r"^[a-z][a-z0-9_]{0,63}$"


class AgentClasses(_Section):
    """The classes that play the agents, by registered name (entry points ``mavsim.agents``
    and ``mavsim.detectors``; never an import path: a scene file is data, not code)."""

    ego: str = Field(
        "ego",
        pattern=REGISTERED_NAME,
        description="The ego's behaviour (registered in mavsim.agents). Default ego.",
    )
    helper: str = Field(
        "helper",
        pattern=REGISTERED_NAME,
        description="Every volunteer's behaviour (registered in mavsim.agents). Default helper.",
    )
    detector: str = Field(
        "tiny_centernet",
        pattern=REGISTERED_NAME,
        description="The detector every agent runs (registered in mavsim.detectors): "
        "tiny_centernet, tiny_centernet_fast, tiny_centernet_balanced, tiny_centernet_fp32, "
        "tiny_centernet_torch (the default on the torch backend). Default tiny_centernet.",
    )


class Episode(_Section):
    """One cooperative-perception episode (``mavsim run``)."""

    steps: int = Field(100, ge=1, le=100_000, description="Steps of dt_s. Default 100.")
    policy: str = Field(
        "proposed",
        description="Helper selection: " + ", ".join(POLICIES) + ". Default proposed.",
    )
    share: Literal["detections", "frames"] = Field(
        "detections",
        description="What helpers share: detections (late fusion) or frames (the ego "
        "detects on the helper images it receives). Default detections.",
    )
    fusion: Literal["nms", "vote", "union"] = Field(
        "nms", description="Late fusion in bird's-eye view. Default nms."
    )
    trigger_fog_below_m: PositiveFloat | None = Field(
        1000.0,
        description="The ego asks for help when the fog optical range is below this (m); "
        "null: always ask. Default 1000.",
    )
    volunteer_deadline_steps: int = Field(
        2, ge=1, le=100, description="Steps the ego waits for Volunteer answers. Default 2."
    )
    roi_ahead_m: tuple[float, float] = Field(
        (5.0, 150.0),
        strict=False,
        description="The ego's region of interest: pedestrians this far ahead of its camera "
        "along the road, in m [min, max]. Default [5, 150].",
    )
    height_prior_m: PositiveFloat | None = Field(
        1.7,
        le=3.0,
        description="Typical pedestrian height in m, a second depth cue when agents put their "
        "boxes on the ground (with the ground contact, by inverse variance); null: ground "
        "contact only. Default 1.7.",
    )
    pose_noise_m: NonNegFloat = Field(
        0.0, le=10.0, description="Std of senders' position error in m. Default 0."
    )
    pose_noise_deg: NonNegFloat = Field(
        0.0, le=10.0, description="Std of senders' yaw error in degrees. Default 0."
    )
    transport: Literal["inprocess", "zenoh"] = Field(
        "inprocess", description="Message bus: inprocess or zenoh (loopback). Default inprocess."
    )
    agents: AgentClasses = Field(default_factory=AgentClasses)

    @model_validator(mode="after")
    def _check(self) -> Episode:
        if self.policy not in POLICIES:
            raise ValueError(f"policy {self.policy!r} is not one of {', '.join(POLICIES)}")
        lo, hi = self.roi_ahead_m
        if not 0 <= lo < hi:
            raise ValueError(
                f"roi_ahead_m must be [min, max] with 0 <= min < max, got [{lo}, {hi}]"
            )
        return self


class Scene(_Section):
    """One experiment."""

    name: str = Field(
        "scene",
        min_length=1,
        max_length=100,
        pattern=r"^[A-Za-z0-9][A-Za-z0-9_-]*$",
        description="Scene name, also the stem of output files: letters, digits, _ and - "
        "(starting with a letter or digit).",
    )
    description: str = Field("", max_length=2000, description="Free text.")
    seed: int = Field(0, ge=0, le=2**63 - 1, description="Master seed. Default 0.")
    road: Road = Field(default_factory=Road)
    traffic: Traffic = Field(default_factory=Traffic)
    ego: Ego = Field(default_factory=Ego)
    pedestrians: Pedestrians = Field(default_factory=Pedestrians)
    distractors: Distractors = Field(default_factory=Distractors)
    incidents: list[Incident] = Field(default_factory=list, max_length=20)
    weather: Weather = Field(default_factory=Weather)
    camera: Camera = Field(default_factory=Camera)
    cp: CooperativePerception = Field(default_factory=CooperativePerception)
    radio: Radio = Field(default_factory=Radio)
    episode: Episode = Field(default_factory=Episode)

    @model_validator(mode="after")
    def _cross(self) -> Scene:
        if self.ego.lane >= self.road.lanes:
            raise ValueError(f"ego.lane ({self.ego.lane}) must be < road.lanes ({self.road.lanes})")
        for k, inc in enumerate(self.incidents):
            if inc.lane >= self.road.lanes:
                raise ValueError(
                    f"incidents.{k}.lane ({inc.lane}) must be < road.lanes ({self.road.lanes})"
                )
        length = self.road.length_m
        if self.ego.start_m >= length:
            raise ValueError(f"ego.start_m ({self.ego.start_m}) must be < road.length_m ({length})")
        for k, inc in enumerate(self.incidents):
            if self.ego.start_m + inc.at_m >= length:
                raise ValueError(
                    f"incidents.{k}.at_m ({inc.at_m}) puts the incident beyond the road end "
                    f"(ego.start_m + at_m must be < road.length_m = {length})"
                )
        if self.road.curve_start_m >= length:
            raise ValueError(
                f"road.curve_start_m ({self.road.curve_start_m}) must be < road.length_m ({length})"
            )
        if self.ego.type not in self.traffic.types:
            raise ValueError(f"ego.type {self.ego.type!r} must be one of traffic.types")
        self._check_explicit_vehicles()
        self._check_explicit_pedestrians()
        self._check_fault_agents()
        self._feasible_budgets()
        check_world_size(self)
        return self

    def _check_explicit_vehicles(self) -> None:
        placed = self.traffic.explicit
        if placed is None:
            return
        ego, length = self.ego, self.road.length_m
        rows = [("ego", 0.0, ego.lane, ego.type)]
        for k, v in enumerate(placed):
            where = f"traffic.explicit.{k}"
            if v.lane >= self.road.lanes:
                raise ValueError(
                    f"{where}.lane ({v.lane}) is off the road: lanes are 0 .. {self.road.lanes - 1}"
                )
            if v.type not in self.traffic.types:
                raise ValueError(f"{where}.type {v.type!r} must be one of traffic.types")
            s = ego.start_m + v.ahead_m
            if not 0.0 <= s < length:
                raise ValueError(
                    f"{where}.ahead_m ({v.ahead_m}) is off the road: ego.start_m + ahead_m must "
                    f"lie in [0, road.length_m = {length})"
                )
            rows.append((where, v.ahead_m, v.lane, v.type))
        stopped_type = "car" if "car" in self.traffic.types else next(iter(self.traffic.types))
        for k, inc in enumerate(self.incidents):
            for j in range(inc.vehicles):
                at = inc.at_m + INCIDENT_SPACING_M * j
                rows.append((f"incidents.{k} (stopped vehicle {j})", at, inc.lane, stopped_type))
        for i, (name_a, s_a, lane_a, type_a) in enumerate(rows):
            for name_b, s_b, lane_b, type_b in rows[i + 1 :]:
                if not (name_a.startswith("traffic") or name_b.startswith("traffic")):
                    continue  # the ego and the incidents as every scene places them
                need = 0.5 * (
                    self.traffic.types[type_a].length_m + self.traffic.types[type_b].length_m
                )
                if lane_a == lane_b and abs(s_a - s_b) < need + PLACEMENT_GAP_M:
                    raise ValueError(
                        f"{name_b} (lane {lane_b}, ahead_m {s_b}) overlaps {name_a} (ahead_m "
                        f"{s_a}): centres of a {type_a} and a {type_b} in one lane must be at "
                        f"least {need + PLACEMENT_GAP_M:g} m apart"
                    )
        ahead = sum(1 for v in placed if v.volunteer and v.ahead_m > 0)
        if ahead < self.cp.volunteers:
            raise ValueError(
                f"traffic.explicit has {ahead} volunteer vehicles ahead of the ego, fewer than "
                f"cp.volunteers ({self.cp.volunteers}): add helpers or lower cp.volunteers"
            )

    def _check_explicit_pedestrians(self) -> None:
        placed = self.pedestrians.explicit
        if placed is None:
            return
        length, edge_m = self.road.length_m, self.road.lanes * self.road.lane_width_m / 2
        for k, p in enumerate(placed):
            where = f"pedestrians.explicit.{k}"
            if not 0.0 <= self.ego.start_m + p.ahead_m < length:
                raise ValueError(
                    f"{where}.ahead_m ({p.ahead_m}) is off the road: ego.start_m + ahead_m must "
                    f"lie in [0, road.length_m = {length})"
                )
            if p.offset_m < -2 * edge_m:
                raise ValueError(
                    f"{where}.offset_m ({p.offset_m}) is beyond the far edge of the "
                    f"carriageway: allowed >= {-2 * edge_m:g} (the road is {2 * edge_m:g} m wide)"
                )

    def _check_fault_agents(self) -> None:
        n = self.cp.volunteers
        f = self.radio.faults
        named = [("radio.faults.dead", a) for a in f.dead]
        for part, items in (("drops", f.drops), ("delays", f.delays)):
            for k, item in enumerate(items):
                named += [
                    (f"radio.faults.{part}.{k}.sender", item.sender),
                    (f"radio.faults.{part}.{k}.receiver", item.receiver),
                ]
        for where, agent in named:
            if agent.startswith("vehicle_") and int(agent[8:]) > n:
                raise ValueError(
                    f"{where}: {agent!r} is not an agent; allowed: *, ego, vehicle_1 .. "
                    f"vehicle_{n} (cp.volunteers = {n})"
                )

    def _feasible_budgets(self) -> None:
        """The ego's power and block budgets must cover M helpers at their minimums."""
        r, m = self.radio, self.cp.select
        need_mw = m * _dbm_to_mw(r.p_min_dbm)
        if r.total_power_mw < need_mw:
            raise ValueError(
                f"radio.total_power_mw ({r.total_power_mw:g}) is below cp.select x p_min "
                f"({m} x {r.p_min_dbm:g} dBm = {need_mw:.6g} mW)"
            )
        if r.total_rbs < m * r.min_rbs:
            raise ValueError(
                f"radio.total_rbs ({r.total_rbs}) is below cp.select x min_rbs "
                f"({m} x {r.min_rbs} = {m * r.min_rbs})"
            )
