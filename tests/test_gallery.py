"""``mavsim gallery`` is reproducible byte for byte: the same frame, written twice, gives the
same PNG file (seeded sensor noise, no timestamps in the PNG)."""

from __future__ import annotations

from pathlib import Path

from mavsim.app.commands.render import GALLERY, annotate, captioned, render_agent, write_png


def test_gallery_frame_is_byte_for_byte(tmp_path: Path) -> None:
    scene, overrides, agent, t_s, caption = GALLERY["fog_150m"]
    paths = []
    for k in range(2):
        frame, _ = render_agent(scene, overrides, agent, t_s)
        path = tmp_path / f"{k}.png"
        write_png(path, captioned(annotate(frame, 2, boxes=True), caption))
        paths.append(path)
    assert paths[0].read_bytes() == paths[1].read_bytes()
