"""``mavsim render`` (one camera frame to PNG) and ``mavsim gallery`` (the docs gallery)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from mavsim.app.overrides import parse_overrides
from mavsim.errors import UserError
from mavsim.scene.names import DEFAULT_SCENE

if TYPE_CHECKING:
    import numpy as np

    from mavsim.sensors import Frame
    from mavsim.world import World

BOX_VISIBLE_MIN = 0.3
BOX_OK_RGB = (40, 220, 40)
BOX_HIDDEN_RGB = (230, 40, 40)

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
    from mavsim.scene import load_scene
    from mavsim.seeding import rng_for
    from mavsim.sensors import Renderer
    from mavsim.world import World

    scene = load_scene(scene_name, overrides)
    world = World.from_scene(scene)
    renderer = Renderer(world, rng_for(scene.seed, "render"))
    return renderer.render_vehicle(world.agent_vehicle(agent), t_s), world


def annotate(frame: Frame, scale: int = 1, boxes: bool = False) -> np.ndarray:
    """RGB image upscaled by ``scale`` (nearest), with ground-truth boxes of pedestrians whose
    visible fraction is >= 0.3 (green) or lower (red) when ``boxes`` (with a legend strip
    below the image)."""
    import cv2
    import numpy as np

    img = frame.image
    if scale > 1:
        img = cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
    img = np.ascontiguousarray(img)
    if boxes:
        gt = frame.pedestrians
        for k in range(len(gt)):
            x1, y1, x2, y2 = (round(float(v) * scale) for v in gt.box_xyxy_px[k])
            ok = gt.visible_fraction[k] >= BOX_VISIBLE_MIN
            cv2.rectangle(img, (x1, y1), (x2, y2), BOX_OK_RGB if ok else BOX_HIDDEN_RGB, 1)
        img = box_legend(img)
    return img


def box_legend(rgb: np.ndarray) -> np.ndarray:
    """The image with a strip below it saying what the green and red boxes mean."""
    import cv2
    import numpy as np

    strip = np.zeros((22, rgb.shape[1], 3), np.uint8)
    pct = round(100 * BOX_VISIBLE_MIN)
    x = 6
    for rgb_box, text in (
        (BOX_OK_RGB, f"pedestrian, visible >= {pct} %"),
        (BOX_HIDDEN_RGB, f"visible < {pct} % (occluded / out of frame)"),
    ):
        cv2.rectangle(strip, (x, 6), (x + 10, 16), rgb_box, 1)
        cv2.putText(
            strip,
            text,
            (x + 15, 15),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.38,
            (255, 255, 255),
            1,
            cv2.LINE_AA,
        )
        x += 20 + cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, 0.38, 1)[0][0]
    return np.concatenate([rgb, strip], axis=0)


def depth_png(frame: Frame, scale: int = 1) -> np.ndarray:
    """The depth map as a grey RGB image (near white, 1 km and beyond black, log scale),
    upscaled by ``scale`` (nearest) like the frame."""
    import cv2
    import numpy as np

    d = np.log1p(np.minimum(frame.depth_m, 1000.0)) / np.log1p(1000.0)
    gray = (255 * (1.0 - d)).astype(np.uint8)
    if scale > 1:
        gray = cv2.resize(gray, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
    return np.repeat(gray[..., None], 3, axis=2)


def captioned(rgb: np.ndarray, caption: str) -> np.ndarray:
    """The image with a black caption strip on top."""
    import cv2
    import numpy as np

    strip = np.zeros((24, rgb.shape[1], 3), np.uint8)
    cv2.putText(
        strip, caption, (6, 17), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA
    )
    return np.concatenate([strip, rgb], axis=0)


def write_png(path: Path, rgb: np.ndarray) -> None:
    """Write an RGB image as PNG, creating parent folders."""
    import cv2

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
        bool, typer.Option(help="Also write the depth map as PNG (log scale, same --scale).")
    ] = False,
    set_: Annotated[
        list[str] | None,
        typer.Option(
            "--set", metavar="KEY=VALUE", help="Scene override, e.g. weather.fog_mor_m=50."
        ),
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
        dpath = out.with_name(out.stem + "_depth.png")
        write_png(dpath, depth_png(frame, scale))
        typer.echo(f"wrote {dpath}")


def gallery_command(
    out: Annotated[
        Path, typer.Option(help="Folder for the PNGs (docs/gallery to update the docs' copy).")
    ] = Path("recordings/gallery"),
    scale: Annotated[int, typer.Option(min=1, max=4, help="Upscale of the contact sheet.")] = 2,
) -> None:
    """Render the documentation gallery: clear, 150 m fog, 50 m fog, strong blur, winding road.

    Byte for byte the same on one machine (seeded noise, PNGs without timestamps); another CPU
    may round the compiled kernels' float arithmetic differently, so the default folder is
    recordings/gallery and the committed docs/gallery changes only when asked to."""
    import numpy as np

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
