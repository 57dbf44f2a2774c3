"""Pictures of the world, as in the paper's Figure 1: PNG frames and animated GIFs.

The renderer only reads `World` state (positions, flags, the score) and never decides a rule
itself, so what it shows is what the core computed. It draws with Pillow alone, in one of two
modes from the same code: RGB for a single frame (antialiased text, exact colours that tests
can check) and palette ('P') mode with one fixed palette for GIF frames, which keeps a
recording at one byte per pixel and lets the GIF encoder store only what changed.

Picture: a header strip (time, pollen, flowers, HD%, failures), the g x g grid with row 0 at
the top and columns left to right, and a legend. Bees are circles (green and labelled with
their id while active; grey with a red X once failed); flowers are squares (purple while
unharvested, orange once harvested); an orphan (unharvested, its owner failed) gets a red
ring; a hard-deadline flower gets a thick dark border. Rows ridden by an active bee are
lightly tinted, to show the trajectories.
"""

from __future__ import annotations

import zlib
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from .core import Turn, World, generate, play

if TYPE_CHECKING:  # only for annotations
    from .config import Config
    from .core.score import Score

__all__ = ["COLORS", "GifRecorder", "cell_box", "draw", "render_episode_gif", "save_png"]

# One fixed table of colours; its order is the palette of every GIF frame.
COLORS: dict[str, tuple[int, int, int]] = {
    "background": (255, 255, 255),
    "grid": (200, 200, 200),
    "row": (232, 244, 232),          # a row ridden by an active bee
    "header": (243, 243, 243),
    "text": (25, 25, 25),
    "bee": (46, 160, 67),
    "bee_edge": (18, 90, 35),
    "bee_label": (255, 255, 255),
    "failed": (150, 150, 150),
    "failed_edge": (90, 90, 90),
    "failed_label": (60, 60, 60),
    "x": (215, 25, 25),              # the failure mark
    "flower": (123, 63, 176),        # unharvested
    "harvested": (245, 145, 30),
    "orphan": (215, 25, 25),         # ring around an orphaned flower
    "hard": (25, 25, 25),            # border of a hard-deadline flower
}
_NAMES = tuple(COLORS)
_INDEX = {name: i for i, name in enumerate(_NAMES)}
_PALETTE = [c for name in _NAMES for c in COLORS[name]]
_PALETTE += [0, 0, 0] * (256 - len(_NAMES))

_PAD = 6
_MIN_CELL = 8
_LEGEND = (("bee", "bee"), ("failed", "failed bee"), ("flower", "flower"),
           ("harvested", "harvested"), ("orphan", "orphan"), ("hard", "hard deadline"))


@lru_cache(maxsize=1)
def _font() -> ImageFont.ImageFont | ImageFont.FreeTypeFont:
    """Pillow's built-in font: no font file to find or download."""
    return ImageFont.load_default()


def _text_size(text: str) -> tuple[int, int, int, int]:
    """(width, height, x offset, y offset) of `text` in the built-in font."""
    left, top, right, bottom = _font().getbbox(text)
    return int(right - left), int(bottom - top), int(left), int(top)


class _Pen:
    """Colour lookup for one image mode, so RGB and palette frames share the drawing code."""

    def __init__(self, mode: str):
        self.mode = mode

    def __getitem__(self, name: str) -> Any:
        return _INDEX[name] if self.mode == "P" else COLORS[name]


@dataclass(frozen=True)
class _Layout:
    """Where everything goes for one (grid, cell, header template); frames of it match."""
    width: int
    height: int
    grid_x: int
    grid_y: int
    header_lines: tuple[tuple[int, ...], ...]   # header item indices, line by line
    line_height: int
    background: Image.Image                     # static parts: strips, grid lines, legend


def _pack(widths: Sequence[int], gap: int, room: int) -> list[list[int]]:
    """Greedy line breaking: item indices per line, each line at most `room` wide."""
    lines: list[list[int]] = [[]]
    used = 0
    for i, w in enumerate(widths):
        need = w if not lines[-1] else used + gap + w
        if lines[-1] and need > room:
            lines.append([i])
            used = w
        else:
            lines[-1].append(i)
            used = need
    return lines


def _header_items(world: World, index: int) -> list[str]:
    s = world.score(index)
    return [f"t = {world.t}/{world.horizon}",
            f"pollen {s.pollen:.1f}/{s.pollen_available:.0f}",
            f"flowers {s.flowers}/{s.flowers_total}",
            f"HD% {s.hd_percent:.1f}",
            f"failures {s.failures}"]


def _header_template(world: World, index: int) -> tuple[str, ...]:
    """The widest header each item can reach in this episode, so the layout never changes."""
    avail = float(world.scenarios[index].pollen.sum())
    T, M, N = world.horizon, world.M, world.N
    return (f"t = {T}/{T}", f"pollen {avail:.1f}/{avail:.0f}", f"flowers {M}/{M}",
            "HD% 100.0", f"failures {N}")


@lru_cache(maxsize=16)
def _layout(grid: int, cell: int, mode: str, template: tuple[str, ...]) -> _Layout:
    pen = _Pen(mode)
    _, text_h, _, _ = _text_size("Ag%/0")
    line_h = text_h + 5
    width = max(grid * cell + 2 * _PAD, 220)
    room = width - 2 * _PAD
    gap = 16
    header_lines = _pack([_text_size(s)[0] for s in template], gap, room)
    header_h = _PAD + len(header_lines) * line_h + _PAD // 2
    grid_x = (width - grid * cell) // 2
    grid_y = header_h + _PAD

    icon = max(10, text_h + 2)
    legend_w = [icon + 4 + _text_size(label)[0] for _, label in _LEGEND]
    legend_lines = _pack(legend_w, 12, room)
    legend_row_h = icon + 4
    legend_y = grid_y + grid * cell + _PAD
    height = legend_y + len(legend_lines) * legend_row_h + _PAD

    img = Image.new(mode, (width, height), pen["background"])
    if mode == "P":
        img.putpalette(_PALETTE)
    d = ImageDraw.Draw(img)
    d.rectangle([0, 0, width - 1, header_h - 1], fill=pen["header"])
    _grid_lines(d, pen, grid_x, grid_y, grid, cell)

    for line_no, line in enumerate(legend_lines):
        x, y = _PAD, legend_y + line_no * legend_row_h
        for i in line:
            kind, label = _LEGEND[i]
            _legend_icon(d, pen, kind, x, y, icon)
            _, _, ox, oy = _text_size(label)
            d.text((x + icon + 4 - ox, y + (icon - text_h) // 2 - oy), label,
                   fill=pen["text"], font=_font())
            x += legend_w[i] + 12
    return _Layout(width=width, height=height, grid_x=grid_x, grid_y=grid_y,
                   header_lines=tuple(tuple(line) for line in header_lines),
                   line_height=line_h, background=img)


def _grid_lines(d: ImageDraw.ImageDraw, pen: _Pen, x0: int, y0: int, grid: int, cell: int,
                rows: range | None = None) -> None:
    """Cell borders; with `rows`, only the vertical ones of those rows (after a row tint)."""
    size = grid * cell
    if rows is None:
        for k in range(grid + 1):
            d.line([x0 + k * cell, y0, x0 + k * cell, y0 + size], fill=pen["grid"])
            d.line([x0, y0 + k * cell, x0 + size, y0 + k * cell], fill=pen["grid"])
        return
    for r in rows:
        for k in range(grid + 1):
            d.line([x0 + k * cell, y0 + r * cell, x0 + k * cell, y0 + (r + 1) * cell],
                   fill=pen["grid"])


def _flower(d: ImageDraw.ImageDraw, pen: _Pen, x: int, y: int, cell: int, *, harvested: bool,
            orphan: bool, hard: bool) -> None:
    """A flower square in the cell whose top-left corner is (x, y)."""
    m = max(2, round(0.17 * cell))
    bw = max(2, round(cell / 13))
    box = [x + m, y + m, x + cell - m, y + cell - m]
    if orphan:
        ring = [max(x + 1, box[0] - bw - 1), max(y + 1, box[1] - bw - 1),
                min(x + cell - 1, box[2] + bw + 1), min(y + cell - 1, box[3] + bw + 1)]
        d.rectangle(ring, outline=pen["orphan"], width=bw)
    fill = pen["harvested"] if harvested else pen["flower"]
    if hard:
        d.rectangle(box, fill=fill, outline=pen["hard"], width=bw)
    else:
        d.rectangle(box, fill=fill)


def _bee(d: ImageDraw.ImageDraw, pen: _Pen, x: int, y: int, cell: int, label: str | None,
         failed: bool) -> None:
    """A bee circle in the cell whose top-left corner is (x, y); failed bees get a red X."""
    c = (cell - 1) / 2
    cx, cy = x + c + 0.5, y + c + 0.5
    r = max(3, round(0.3 * cell))
    edge = max(1, round(cell / 20))
    d.ellipse([cx - r, cy - r, cx + r, cy + r], fill=pen["failed" if failed else "bee"],
              outline=pen["failed_edge" if failed else "bee_edge"], width=edge)
    if label is not None:
        w, h, ox, oy = _text_size(label)
        d.text((round(cx - w / 2 - ox), round(cy - h / 2 - oy)), label,
               fill=pen["failed_label" if failed else "bee_label"], font=_font())
    if failed:
        k = r * 0.8
        xw = max(2, round(cell / 12))
        d.line([cx - k, cy - k, cx + k, cy + k], fill=pen["x"], width=xw)
        d.line([cx - k, cy + k, cx + k, cy - k], fill=pen["x"], width=xw)


def _legend_icon(d: ImageDraw.ImageDraw, pen: _Pen, kind: str, x: int, y: int,
                 size: int) -> None:
    # the same marks as on the grid, drawn in a small cell of their own
    if kind in ("bee", "failed"):
        _bee(d, pen, x, y, size + 4, None, failed=kind == "failed")
    else:
        _flower(d, pen, x - 2, y - 2, size + 4, harvested=kind == "harvested",
                orphan=kind == "orphan", hard=kind == "hard")


def _render(world: World, index: int, cell: int, mode: str) -> Image.Image:
    if not 0 <= index < world.B:
        raise IndexError(f"scenario index {index} out of range for a batch of {world.B}")
    if cell < _MIN_CELL:
        raise ValueError(f"cell must be at least {_MIN_CELL} pixels, got {cell}")
    g = world.grid
    template = _header_template(world, index)
    lay = _layout(g, int(cell), mode, template)
    img = lay.background.copy()
    pen = _Pen(mode)
    d = ImageDraw.Draw(img)

    # header
    items = _header_items(world, index)
    for line_no, line in enumerate(lay.header_lines):
        x, y = _PAD, _PAD + line_no * lay.line_height
        for i in line:
            _, _, ox, oy = _text_size(items[i])
            d.text((x - ox, y - oy), items[i], fill=pen["text"], font=_font())
            x += _text_size(template[i])[0] + 16

    x0, y0 = lay.grid_x, lay.grid_y
    alive = np.asarray(world.alive[index], dtype=bool)
    bee_row = np.asarray(world.bee_row[index])
    bee_col = np.asarray(world.bee_col[index])

    # rows ridden by active bees
    tinted = sorted({int(r) for r in bee_row[alive]})
    for r in tinted:
        d.rectangle([x0 + 1, y0 + r * cell + 1, x0 + g * cell - 1, y0 + (r + 1) * cell - 1],
                    fill=pen["row"])
    if tinted:
        _grid_lines(d, pen, x0, y0, g, cell, rows=tinted)

    # flowers
    harvested = np.asarray(world.harvested[index], dtype=bool)
    orphan = np.asarray(world.orphan_flags()[index], dtype=bool)
    hard = np.asarray(world.hard[index], dtype=bool)
    for j, (r, c) in enumerate(zip(world.flower_row[index].tolist(),
                                   world.flower_col[index].tolist(), strict=True)):
        _flower(d, pen, x0 + c * cell, y0 + r * cell, cell, harvested=bool(harvested[j]),
                orphan=bool(orphan[j]), hard=bool(hard[j]))

    # bees: failed ones first, so an active bee is never hidden under a mark
    show_labels = cell >= 20
    for i in sorted(range(world.N), key=lambda i: bool(alive[i])):
        r, c = int(bee_row[i]), int(bee_col[i])
        _bee(d, pen, x0 + c * cell, y0 + r * cell, cell,
             str(i) if show_labels else None, failed=not alive[i])
    return img


def draw(world: World, index: int = 0, cell: int = 40) -> Image.Image:
    """One RGB frame of scenario `index`: for a look at a state, a figure, or a test."""
    return _render(world, index, cell, "RGB")


def cell_box(world: World, row: int, col: int, index: int = 0,
             cell: int = 40) -> tuple[int, int, int, int]:
    """Pixel box (x0, y0, x1, y1), x1/y1 exclusive, of grid cell (row, col) in `draw`'s frame;
    for overlays and for tests that check what a cell shows."""
    lay = _layout(world.grid, int(cell), "RGB", _header_template(world, index))
    x0, y0 = lay.grid_x + col * cell, lay.grid_y + row * cell
    return x0, y0, x0 + cell, y0 + cell


def save_png(world: World, path: str | Path, index: int = 0, cell: int = 40) -> None:
    """Write one frame as PNG (parent folders are made), e.g. the final state of a run."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    draw(world, index, cell).save(path, format="PNG")


class GifRecorder:
    """Collects frames of an episode for an animated GIF; pass it as `on_step=`.

    It keeps the frames at t = 0, every, 2*every, ... and always the final one
    (t == horizon). Frames are palette images with one fixed palette, held zlib-compressed
    (mostly flat colour, a few KB each) until `save`, so a long recording stays small.
    """

    def __init__(self, path: str | Path, index: int = 0, cell: int = 40, every: int = 1,
                 fps: float = 10):
        if every < 1:
            raise ValueError(f"every must be at least 1, got {every}")
        if fps <= 0:
            raise ValueError(f"fps must be positive, got {fps}")
        self.path = Path(path)
        self.index, self.cell, self.every, self.fps = index, cell, int(every), fps
        self.times: list[int] = []           # world.t of each kept frame
        self._frames: list[bytes] = []
        self._size: tuple[int, int] | None = None

    def __call__(self, world: World, turn: Turn | None = None) -> None:
        """Keep a frame of `world` (an `on_step` hook of bee_sim.core.play)."""
        t = int(world.t)
        if t % self.every and t < world.horizon:
            return
        frame = _render(world, self.index, self.cell, "P")
        if self._size is None:
            self._size = frame.size
        elif frame.size != self._size:
            raise ValueError(f"frame of size {frame.size} does not match the recording's "
                             f"{self._size}: one recorder per world shape")
        self._frames.append(zlib.compress(frame.tobytes(), 1))
        self.times.append(t)

    @property
    def n_frames(self) -> int:
        # a property, not __len__: callers test `if on_step:`, and an empty recorder must
        # still be truthy
        return len(self._frames)

    def frame(self, i: int) -> Image.Image:
        """The i-th kept frame, as a palette image."""
        assert self._size is not None
        img = Image.frombytes("P", self._size, zlib.decompress(self._frames[i]))
        img.putpalette(_PALETTE)
        return img

    def save(self) -> Path:
        """Write the animated GIF (looping) and return its path."""
        if not self._frames:
            raise RuntimeError("no frames recorded: pass the recorder as on_step= first")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        duration = max(1, round(1000 / self.fps))
        rest = (self.frame(i) for i in range(1, self.n_frames))
        self.frame(0).save(self.path, format="GIF", save_all=True, append_images=rest,
                           duration=duration, loop=0, optimize=False)
        return self.path


class _Policy(Protocol):
    """What `render_episode_gif` needs of a policy (bee_sim.policies.Policy has it)."""

    def reset(self, seed: int | None = None) -> None: ...

    def act(self, obs: Any) -> tuple[np.ndarray, np.ndarray | None]: ...


def render_episode_gif(cfg: Config, policy: _Policy, seed: int, path: str | Path,
                       **kw: Any) -> Score:
    """Play one episode of `policy` on the scenario of `seed`, write it as a GIF, return the
    score; `kw` goes to GifRecorder (cell, every, fps).

    It plays the episode as `bee_sim.episode.run_episode` does (same scenario, same policy
    reset, the same play loop, so the same score).
    """
    kw.setdefault("index", 0)
    recorder = GifRecorder(path, **kw)
    scenario = generate(cfg, seed)
    world = World(cfg, [scenario])
    policy.reset(scenario.seed)
    recorder(world)
    play(world, policy, on_step=recorder)
    recorder.save()
    return world.score(0)
