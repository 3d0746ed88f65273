"""``mavsim render`` (one camera frame to PNG) and ``mavsim gallery`` (the docs gallery)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import cv2
import numpy as np
import typer

from mavsim.app.overrides import parse_overrides
from mavsim.errors import UserError
from mavsim.scene import DEFAULT_SCENE, load_scene
from mavsim.seeding import rng_for
from mavsim.sensors import Frame, Renderer
from mavsim.world import World

BOX_VISIBLE_MIN = 0.3

# Gallery frames show the renderer, so pedestrians stand close (10-90 m ahead of the ego).
CLOSE_PEDS: dict[str, Any] = {"pedestrians.count": 14, "pedestrians.interval_m": [10.0, 90.0]}
# name -> (scene, overrides, agent, time in s, caption)
GALLERY: dict[str, tuple[str, dict[str, Any], str, float, str]] = {
    "clear": ("clear_highway", CLOSE_PEDS, "vehicle_2", 0.0, "clear weather"),
    "fog_150m": (
        "foggy_highway",
        {**CLOSE_PEDS, "weather.fog_mor_m": 150.0},
        "vehicle_2",
        0.0,
        "fog, 150 m optical range",
    ),
    "fog_50m": (
        "foggy_highway",
        {**CLOSE_PEDS, "weather.fog_mor_m": 50.0},
        "vehicle_2",
        0.0,
        "fog, 50 m optical range",
    ),
    "strong_blur": (
        "clear_highway",
        {**CLOSE_PEDS, "camera.exposure_s": 0.03},
        "vehicle_2",
        0.0,
        "exposure 30 ms: strong motion blur",
    ),
    "winding_road_ego": (
        "winding_road",
        {},
        "ego",
        0.0,
        "winding road: the ego cannot see the accident",
    ),
    "winding_road_helper": ("winding_road", {}, "vehicle_4", 0.0, "winding road: helper 4 sees it"),
}


def render_agent(
    scene_name: str, overrides: dict[str, Any], agent: str, t_s: float
) -> tuple[Frame, World]:
    """Render one agent's camera of a scene at time ``t_s``."""
    scene = load_scene(scene_name, overrides)
    world = World.from_scene(scene)
    renderer = Renderer(world, rng_for(scene.seed, "render"))
    return renderer.render_vehicle(world.agent_vehicle(agent), t_s), world


def annotate(frame: Frame, scale: int = 1, boxes: bool = False) -> np.ndarray:
    """RGB image upscaled by ``scale`` (nearest), with ground-truth boxes of pedestrians whose
    visible fraction is >= 0.3 (green) or lower (red) when ``boxes``."""
    img = frame.image
    if scale > 1:
        img = cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
    img = np.ascontiguousarray(img)
    if boxes:
        gt = frame.pedestrians
        for k in range(len(gt)):
            x1, y1, x2, y2 = (round(float(v) * scale) for v in gt.box_xyxy_px[k])
            ok = gt.visible_fraction[k] >= BOX_VISIBLE_MIN
            cv2.rectangle(img, (x1, y1), (x2, y2), (40, 220, 40) if ok else (230, 40, 40), 1)
    return img


def captioned(rgb: np.ndarray, caption: str) -> np.ndarray:
    """The image with a black caption strip on top."""
    strip = np.zeros((24, rgb.shape[1], 3), np.uint8)
    cv2.putText(
        strip, caption, (6, 17), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA
    )
    return np.concatenate([strip, rgb], axis=0)


def write_png(path: Path, rgb: np.ndarray) -> None:
    """Write an RGB image as PNG, creating parent folders."""
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)):
        raise UserError(f"{path}: could not write the PNG (check the folder and the extension)")


def render_command(
    scene: Annotated[str, typer.Argument(help="Scene name or file.")] = DEFAULT_SCENE,
    agent: Annotated[str, typer.Option(help="ego or vehicle_K.")] = "ego",
    t: Annotated[float, typer.Option("--t", min=0.0, help="World time in s.")] = 0.0,
    out: Annotated[Path, typer.Option(help="PNG to write.")] = Path("recordings/frame.png"),
    scale: Annotated[int, typer.Option(min=1, max=8, help="Nearest-neighbour upscale.")] = 1,
    boxes: Annotated[bool, typer.Option(help="Draw ground-truth pedestrian boxes.")] = False,
    depth: Annotated[
        bool, typer.Option(help="Also write the depth map as PNG (log scale).")
    ] = False,
    set_: Annotated[
        list[str] | None, typer.Option("--set", help="Scene override KEY.PATH=VALUE.")
    ] = None,
) -> None:
    """Render one agent's camera frame to PNG."""
    frame, _ = render_agent(scene, parse_overrides(set_ or []), agent, t)
    write_png(out, annotate(frame, scale, boxes))
    typer.echo(
        f"wrote {out} ({len(frame.pedestrians)} pedestrians in view, "
        f"{int((frame.pedestrians.visible_fraction >= BOX_VISIBLE_MIN).sum())} "
        "with visible fraction >= 0.3)"
    )
    if depth:
        d = np.log1p(np.minimum(frame.depth_m, 1000.0)) / np.log1p(1000.0)
        gray = (255 * (1.0 - d)).astype(np.uint8)
        dpath = out.with_name(out.stem + "_depth.png")
        write_png(dpath, np.repeat(gray[..., None], 3, axis=2))
        typer.echo(f"wrote {dpath}")


def gallery_command(
    out: Annotated[Path, typer.Option(help="Folder for the PNGs.")] = Path("docs/gallery"),
    scale: Annotated[int, typer.Option(min=1, max=4, help="Upscale of the contact sheet.")] = 2,
) -> None:
    """Render the documentation gallery: clear, 150 m fog, 50 m fog, strong blur, winding road."""
    tiles = []
    for name, (scene, overrides, agent, t_s, caption) in GALLERY.items():
        frame, _ = render_agent(scene, overrides, agent, t_s)
        write_png(out / f"{name}.png", frame.image)
        tiles.append(captioned(annotate(frame, scale), caption))
    if len(tiles) % 2:
        tiles.append(np.zeros_like(tiles[0]))
    rows = [np.concatenate(tiles[i : i + 2], axis=1) for i in range(0, len(tiles), 2)]
    write_png(out / "gallery.png", np.concatenate(rows, axis=0))
    typer.echo(f"wrote {len(GALLERY)} frames and {out / 'gallery.png'}")
