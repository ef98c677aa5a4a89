"""curvetrack animate: videos of saved runs, read back by the library that wrote them."""

from __future__ import annotations

import numpy as np
import pytest

SMALL = "scenarios/dmpc-distributed-small.toml"


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    from curvetrack.cli import main

    root = tmp_path_factory.mktemp("runs")
    made = {}
    for name, argv in (("dmpc", [SMALL, "--set", "duration=3.0", "--set", 'mpc.solver="fast"']),
                       ("quad", ["scenarios/quad-4.toml", "--set", "duration=2.0"])):
        with pytest.raises(SystemExit) as done:
            main(["run", *argv, "--out", str(root / name), "-q", "--no-report"])
        assert done.value.code == 0
        made[name] = root / name
    return made


@pytest.mark.parametrize("which, duration", [("dmpc", 3.0), ("quad", 2.0)])
def test_an_mp4_has_duration_times_fps_frames_and_reads_back(which, duration, runs, run_main):
    import imageio_ffmpeg

    out = runs[which] / "movie.mp4"
    code, stdout, err = run_main(["animate", str(runs[which]), "--out", str(out), "--fps", "8"])
    assert code == 0, err
    frames, seconds = imageio_ffmpeg.count_frames_and_secs(str(out))
    assert frames == round(duration * 8) and seconds == pytest.approx(duration, abs=0.2)
    reader = imageio_ffmpeg.read_frames(str(out))
    meta = next(reader)
    first = np.frombuffer(next(reader), dtype=np.uint8)
    reader.close()
    assert meta["size"] == (800, 600) and first.size == 800 * 600 * 3 and first.std() > 5  # a picture, not a blank


def test_a_gif_at_double_speed_has_half_the_frames(runs, run_main):
    from PIL import Image

    out = runs["dmpc"] / "movie.gif"
    code, _, err = run_main(["animate", str(runs["dmpc"]), "--out", str(out), "--fps", "10", "--speed", "2",
                             "--colour", "theta", "--no-links"])
    assert code == 0, err
    assert Image.open(out).n_frames == 15


@pytest.mark.parametrize("args, key", [(["--fps", "0"], "--fps"), (["--fps", "-3"], "--fps"), (["--speed", "0"], "--speed"),
                                       (["--out", "x.avi"], "--out"), (["--colour", "pink"], "--colour")])
def test_bad_animation_input_is_refused_in_one_line_and_nothing_is_written(args, key, runs, run_main, tmp_path):
    before = sorted(p.name for p in runs["dmpc"].iterdir())
    code, _, err = run_main(["animate", str(runs["dmpc"]), *args])
    assert code == 2 and len(err.strip().splitlines()) == 1 and key in err, err
    assert sorted(p.name for p in runs["dmpc"].iterdir()) == before
    code, _, err = run_main(["animate", str(tmp_path)])
    assert code == 2 and "metrics.json" in err and list(tmp_path.iterdir()) == []


def test_a_moving_obstacle_is_drawn_where_it_is_at_every_frame(tmp_path, run_main):
    from curvetrack.experiments.result import RunResult
    from curvetrack.views.animate import _Planar

    out = tmp_path / "moving"
    code, _, err = run_main(["run", "scenarios/dmpc-moving-obstacle.toml", "--out", str(out), "-q", "--no-report",
                             "--no-plots", "--set", "duration=4.0", "--set", "robots.count=3"])
    assert code == 0, err
    scene = _Planar(RunResult.load(out), "distance", True)
    try:
        for k in (0, len(scene.t) // 2, len(scene.t) - 1):
            scene.frame(k)
            # the outline: 48 points round the circle (the first repeated at the end), closed once more by the patch
            drawn = np.asarray(scene.obstacle_patches[0].get_xy())[:-2].mean(axis=0)
            t = scene.t[k]
            assert np.allclose(drawn, [2.5 * np.cos(0.13 * t + 3.1416), 0.3 * np.sin(0.1 * t)], atol=1e-9)
    finally:
        scene.close()
