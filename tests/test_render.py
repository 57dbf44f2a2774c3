"""The renderer draws what the world holds, and only reads it."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

from bee_sim import render
from bee_sim.config import load_config
from bee_sim.core import World, generate
from bee_sim.episode import run_episode
from bee_sim.policies import make_policy

CELL = 40


# ---------------------------------------------------------------- colour tests, by hue

def orange(px) -> bool:
    r, g, b = px[:3]
    return r > 200 and 90 < g < 200 and b < 90


def purple(px) -> bool:
    r, g, b = px[:3]
    return b > 130 and 70 < r < 190 and g < 110


def red(px) -> bool:
    r, g, b = px[:3]
    return r > 170 and g < 80 and b < 80


def green(px) -> bool:
    r, g, b = px[:3]
    return g > 120 and r < 100 and b < 110


def dark(px) -> bool:
    return max(px[:3]) < 60


# ---------------------------------------------------------------- fixtures

@pytest.fixture(scope="module")
def cfg():
    return load_config("tiny")


def final_world(cfg, seed):
    seen = []
    run_episode(cfg, make_policy("greedy", cfg), seed=seed,
                on_step=lambda w: seen.append(w) if not seen else None)
    return seen[0]


@pytest.fixture(scope="module")
def ended(cfg):
    """A finished tiny episode that shows every kind of mark in a cell no bee covers."""
    for seed in range(30):
        w = final_world(cfg, seed)
        bee_cells = set(zip(w.bee_row[0].tolist(), w.bee_col[0].tolist(), strict=True))
        free = np.array([(r, c) not in bee_cells for r, c in
                         zip(w.flower_row[0].tolist(), w.flower_col[0].tolist(), strict=True)])
        orphan = w.orphan_flags()[0]
        harvested = w.harvested[0]
        kinds = {
            "harvested": np.flatnonzero(free & harvested),
            "open": np.flatnonzero(free & ~harvested & ~orphan),
            "orphan": np.flatnonzero(free & orphan),
            "hard": np.flatnonzero(free & w.hard[0]),
            "soft": np.flatnonzero(free & ~w.hard[0]),
        }
        if (all(len(v) for v in kinds.values()) and (~w.alive[0]).any()
                and w.alive[0].any()):
            return w, kinds
    pytest.fail("no tiny seed below 30 shows every mark; the fixture needs another search")


def centre(world, row, col, cell=CELL):
    x0, y0, x1, y1 = render.cell_box(world, row, col, cell=cell)
    return (x0 + x1) // 2, (y0 + y1) // 2


def cell_pixels(img, world, row, col, cell=CELL):
    box = render.cell_box(world, row, col, cell=cell)
    return [tuple(p) for p in np.asarray(img.crop(box).convert("RGB")).reshape(-1, 3)]


def flower_cell(world, j, index=0):
    return int(world.flower_row[index, j]), int(world.flower_col[index, j])


# ---------------------------------------------------------------- frames

def test_png_is_an_rgb_image_of_the_frame_size(cfg, ended, tmp_path):
    w, _ = ended
    path = tmp_path / "sub" / "final.png"
    render.save_png(w, path, cell=CELL)
    with Image.open(path) as img:
        img.verify()
    with Image.open(path) as img:
        assert img.format == "PNG"
        assert img.mode == "RGB"
        assert img.size == render.draw(w, cell=CELL).size
        width, height = img.size
    g = cfg.env.grid
    assert width >= g * CELL and height > g * CELL      # grid plus header and legend
    x0, y0, _, _ = render.cell_box(w, 0, 0, cell=CELL)
    x1, y1, _, _ = render.cell_box(w, g - 1, g - 1, cell=CELL)
    assert x0 >= 0 and x1 + CELL <= width and y0 > 0 and y1 + CELL < height
    small = render.draw(w, cell=CELL // 2)
    assert small.size[1] < height                        # the cell size scales the grid


def test_frame_size_does_not_depend_on_the_state(cfg, ended):
    w, _ = ended
    start = World(cfg, [w.scenarios[0]])
    assert render.draw(start).size == render.draw(w).size


def test_harvested_flowers_are_orange_and_open_ones_purple(ended):
    w, kinds = ended
    img = render.draw(w, cell=CELL)
    for j in kinds["harvested"]:
        assert orange(img.getpixel(centre(w, *flower_cell(w, j)))), f"flower {j}"
    for j in kinds["open"]:
        assert purple(img.getpixel(centre(w, *flower_cell(w, j)))), f"flower {j}"
    for j in kinds["orphan"]:
        assert purple(img.getpixel(centre(w, *flower_cell(w, j)))), f"flower {j}"


def test_at_the_start_every_flower_is_purple(cfg, ended):
    w, _ = ended
    start = World(cfg, [w.scenarios[0]])
    img = render.draw(start, cell=CELL)
    bee_cells = set(zip(start.bee_row[0].tolist(), start.bee_col[0].tolist(), strict=True))
    for j in range(start.M):
        rc = flower_cell(start, j)
        if rc not in bee_cells:
            assert purple(img.getpixel(centre(start, *rc)))


def test_orphans_are_ringed_in_red_and_other_flowers_are_not(ended):
    w, kinds = ended
    img = render.draw(w, cell=CELL)
    for j in kinds["orphan"]:
        assert any(red(p) for p in cell_pixels(img, w, *flower_cell(w, j))), f"orphan {j}"
    for j in np.concatenate([kinds["open"], kinds["harvested"]]):
        assert not any(red(p) for p in cell_pixels(img, w, *flower_cell(w, j))), f"flower {j}"


def test_hard_deadline_flowers_have_a_dark_border(ended):
    w, kinds = ended
    img = render.draw(w, cell=CELL)

    def dark_left_of_centre(j):
        x0, y0, x1, y1 = render.cell_box(w, *flower_cell(w, j), cell=CELL)
        cy = (y0 + y1) // 2
        return any(dark(img.getpixel((x, cy))) for x in range(x0 + 1, (x0 + x1) // 2))

    assert all(dark_left_of_centre(j) for j in kinds["hard"])
    assert not any(dark_left_of_centre(j) for j in kinds["soft"])


def test_failed_bees_carry_the_red_mark_and_active_bees_are_green(ended):
    w, _ = ended
    img = render.draw(w, cell=CELL)
    for i in range(w.N):
        rc = int(w.bee_row[0, i]), int(w.bee_col[0, i])
        pixels = cell_pixels(img, w, *rc)
        if w.alive[0, i]:
            assert sum(green(p) for p in pixels) > CELL * CELL // 10, f"bee {i}"
            assert not any(red(p) for p in pixels), f"bee {i}"
        else:
            assert red(img.getpixel(centre(w, *rc))), f"bee {i}"
            assert not any(green(p) for p in pixels), f"bee {i}"


def test_a_bee_that_fails_changes_its_mark(cfg):
    world = World(cfg, [generate(cfg, 3)])
    i = int(np.flatnonzero(world.alive[0])[0])
    rc = int(world.bee_row[0, i]), int(world.bee_col[0, i])
    assert not red(render.draw(world).getpixel(centre(world, *rc)))
    world.lose(0, [i])
    assert red(render.draw(world).getpixel(centre(world, *rc)))


def test_the_header_changes_with_time(cfg, ended):
    w, _ = ended
    start = World(cfg, [w.scenarios[0]])
    _, grid_top, _, _ = render.cell_box(w, 0, 0)
    a = np.asarray(render.draw(start))[:grid_top]
    b = np.asarray(render.draw(w))[:grid_top]
    assert (a != b).any()
    assert (b < 100).any()                               # there is dark text in it


def test_index_picks_the_scenario_of_a_batch(cfg):
    world = World(cfg, [generate(cfg, 0), generate(cfg, 1)])
    cells0 = set(zip(world.flower_row[0].tolist(), world.flower_col[0].tolist(), strict=True))
    bees = {(int(r), int(c)) for b in range(2)
            for r, c in zip(world.bee_row[b], world.bee_col[b], strict=True)}
    only1 = [rc for rc in zip(world.flower_row[1].tolist(), world.flower_col[1].tolist(),
                              strict=True)
             if rc not in cells0 and rc not in bees]
    assert only1, "scenarios 0 and 1 should differ somewhere"
    rc = only1[0]
    assert purple(render.draw(world, index=1).getpixel(centre(world, *rc)))
    assert not purple(render.draw(world, index=0).getpixel(centre(world, *rc)))
    j = int(np.flatnonzero((world.flower_row[1] == rc[0]) & (world.flower_col[1] == rc[1]))[0])
    world.harvested[1, j] = True              # state set by hand: the renderer only reads it
    assert orange(render.draw(world, index=1).getpixel(centre(world, *rc)))
    with pytest.raises(IndexError):
        render.draw(world, index=2)


def test_drawing_does_not_modify_the_world(ended, tmp_path):
    w, _ = ended

    def snapshot():
        arrays = {k: v.copy() for k, v in vars(w).items() if isinstance(v, np.ndarray)}
        stats = {k: v.copy() for k, v in w.stats.items()}
        return w.t, arrays, stats, w.score(0)

    before = snapshot()
    render.draw(w)
    render.save_png(w, tmp_path / "a.png")
    rec = render.GifRecorder(tmp_path / "a.gif")
    rec(w)
    rec.save()
    after = snapshot()
    assert before[0] == after[0] and before[3] == after[3]
    assert before[1].keys() == after[1].keys()
    for k in before[1]:
        np.testing.assert_array_equal(before[1][k], after[1][k], err_msg=k)
    for k in before[2]:
        np.testing.assert_array_equal(before[2][k], after[2][k], err_msg=k)


# ---------------------------------------------------------------- GIFs

@pytest.mark.parametrize("every, times", [(1, list(range(41))),
                                          (7, [0, 7, 14, 21, 28, 35, 40]),
                                          (40, [0, 40]), (100, [0, 40])])
def test_gif_keeps_every_nth_frame_and_the_last(cfg, tmp_path, every, times):
    assert cfg.env.horizon == 40
    rec = render.GifRecorder(tmp_path / "ep.gif", every=every, fps=20)
    run_episode(cfg, make_policy("greedy", cfg), seed=0, on_step=rec)
    assert rec.times == times
    path = rec.save()
    assert path == tmp_path / "ep.gif"
    with Image.open(path) as gif:
        assert gif.format == "GIF"
        assert gif.n_frames == len(times)
        assert gif.info.get("loop") == 0
        assert gif.info.get("duration") == 50
        sizes = set()
        for k in range(gif.n_frames):
            gif.seek(k)
            sizes.add(gif.size)
    assert sizes == {rec.frame(0).size}
    assert all(rec.frame(k).mode == "P" for k in range(rec.n_frames))


def test_gif_last_frame_shows_the_final_state(cfg, ended, tmp_path):
    w, kinds = ended
    seed = w.scenarios[0].seed
    path = tmp_path / "ep.gif"
    score = render.render_episode_gif(cfg, make_policy("greedy", cfg), seed, path,
                                      cell=CELL, every=9)
    assert score == run_episode(cfg, make_policy("greedy", cfg), seed=seed).score
    with Image.open(path) as gif:
        gif.seek(gif.n_frames - 1)
        last = gif.convert("RGB")
    assert last.size == render.draw(w, cell=CELL).size
    for j in kinds["harvested"]:
        assert orange(last.getpixel(centre(w, *flower_cell(w, j))))
    for j in kinds["open"]:
        assert purple(last.getpixel(centre(w, *flower_cell(w, j))))


def test_recorder_checks_its_arguments(cfg, tmp_path):
    with pytest.raises(ValueError):
        render.GifRecorder(tmp_path / "x.gif", every=0)
    with pytest.raises(ValueError):
        render.GifRecorder(tmp_path / "x.gif", fps=0)
    with pytest.raises(RuntimeError):
        render.GifRecorder(tmp_path / "x.gif").save()
    rec = render.GifRecorder(tmp_path / "x.gif")
    assert rec                                # truthy while empty: `if on_step:` must call it
    rec(World(cfg, [generate(cfg, 0)]))
    with pytest.raises(ValueError):           # a world of another shape would break the GIF
        rec(World(load_config(), [generate(load_config(), 0)]))


def test_render_imports_neither_torch_nor_rclpy_nor_matplotlib():
    code = ("import sys, bee_sim.render; "
            "bad = [m for m in ('torch', 'rclpy', 'matplotlib') if m in sys.modules]; "
            "assert not bad, bad")
    subprocess.run([sys.executable, "-c", code], check=True)
