"""Typed results: metrics read by attribute and saved with every key, the trajectory and the
sweep tables as pandas frames, results loaded by directory, shipped scenarios run by name, and
the command line's tables and pages of them."""

from __future__ import annotations

import json
import socket
import threading

import numpy as np
import pytest

import curvetrack as ct
from curvetrack.experiments.metrics import CascadeMetrics, DmpcMetrics
from curvetrack.scenario import load_scenario


@pytest.fixture(scope="module")
def dmpc_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    result = ct.run(load_scenario("dmpc-distributed-small", ["duration=1.0", 'mpc.solver="fast"', "robots.count=5"]))
    result.save(out, plots=False)
    return out, result


def test_metrics_are_typed_and_saved_with_every_key(dmpc_run):
    out, result = dmpc_run
    m = result.metrics
    assert isinstance(m, DmpcMetrics) and m.robots == 5 and m.cycles == 10 and m["collisions"] == m.collisions
    saved = json.loads((out / "metrics.json").read_text())
    assert set(saved) == set(DmpcMetrics.model_fields) and saved["solve_time_ms"]["median"] == m.solve_time_ms.median
    again = ct.RunResult.load(out)
    assert again.metrics == m and again.kind == "dmpc"


def test_the_trajectory_as_a_tidy_frame(dmpc_run):
    _, result = dmpc_run
    frame = result.to_pandas()
    samples, robots = result.position.shape[:2]
    assert len(frame) == samples * robots
    assert {"t", "robot", "x", "y", "vx", "vy", "theta_1", "theta_2", "W", "neighbour_count"} <= set(frame.columns)
    robot3 = frame[frame.robot == 3]
    np.testing.assert_array_equal(robot3[["x", "y"]].to_numpy(), result.position[:, 3])
    np.testing.assert_array_equal(robot3["theta_2"].to_numpy()[:-1], result.arrays["theta"][:, 3, 1])
    assert np.isnan(robot3["theta_2"].to_numpy()[-1])  # theta is applied from a sample to the next
    np.testing.assert_array_equal(frame.groupby("t")["W"].first().to_numpy(), result.W)


def test_a_cascade_result_has_its_own_metrics_and_frame():
    result = ct.run(load_scenario("quad-4", ["duration=0.5"]))
    assert isinstance(result.metrics, CascadeMetrics) and result.metrics.robots == 4
    saved = result.metrics.to_json()
    assert saved["kind"] == "cascade" and saved["colliding_pairs"] == saved["collision_pairs"]  # the old name kept
    frame = result.to_pandas()
    assert {"x", "y", "z", "roll", "pitch", "yaw", "thrust", "alpha_1", "alpha_2"} <= set(frame.columns)


def test_a_damaged_metrics_file_is_refused_in_one_line(dmpc_run, tmp_path):
    out, _ = dmpc_run
    for name in ("trajectory.npz", "scenario.json"):
        (tmp_path / name).write_bytes((out / name).read_bytes())
    (tmp_path / "metrics.json").write_text(json.dumps({"collisions": "many"}))
    from curvetrack.experiments.result import RunDirectoryError

    with pytest.raises(RunDirectoryError) as error:
        ct.RunResult.load(tmp_path)
    assert "metrics.json: damaged (collisions" in str(error.value) and len(str(error.value).splitlines()) == 1


def test_a_sweep_as_frames(tmp_path, run_main):
    sweep = tmp_path / "s.toml"
    sweep.write_text('name = "tiny"\nbase = "' + str(ct.scenario.library.data_directory("scenario") /
                                                    "dmpc-distributed-small.toml") + '"\nseed = 5\n'
                     'set = { duration = 0.3, "mpc.solver" = "fast", "robots.count" = 4 }\n'
                     '[grid]\n"mpc.avoidance" = ["exponential", "set"]\n[[series]]\nlabel = "single"\ntrials = 2\n')
    code, out, err = run_main(["sweep", str(sweep), "--out", str(tmp_path / "out"), "--workers", "1"])
    assert code == 0, err
    saved = ct.load(tmp_path / "out")
    assert isinstance(saved, ct.SweepResult) and saved.kind == "dmpc" and saved.name == "tiny"
    trials = saved.to_pandas()
    assert len(trials) == 4 and trials["collisions"].dtype.kind == "i" and trials["W_final"].dtype.kind == "f"
    configurations = saved.to_pandas("configurations")
    assert list(configurations["trials_done"]) == [2, 2]
    code, text, err = run_main(["report", "--markdown", str(tmp_path / "out")])
    assert code == 0 and "| single exponential |" in text and "**tiny**" in text


def test_report_markdown_of_runs_and_pages_that_read_well(dmpc_run, run_main):
    out, result = dmpc_run
    code, text, err = run_main(["report", "--markdown", str(out), str(out)])
    lines = text.strip().splitlines()
    assert code == 0 and len(lines) == 4 and lines[0].startswith("| run | robots |"), text
    code, _, err = run_main(["report", str(out)])
    page = (out / "report.html").read_text()
    assert code == 0 and "<td>None</td>" not in page and "<td>True</td>" not in page and "{&#x27;median" not in page
    assert "<td>solve_time_ms</td><td>median " in page


def test_a_script_in_a_run_directory_does_not_reach_the_page(dmpc_run, tmp_path):
    from curvetrack.views.html import run_page

    _, result = dmpc_run
    result.metrics.first_contact_s["</script><script>alert(1)</script>"] = 1.0
    page = run_page(result, tmp_path / "report.html", tmp_path).read_text()
    assert "</script><script>alert(1)" not in page
    del result.metrics.first_contact_s["</script><script>alert(1)</script>"]


def test_shipped_scenarios_run_by_name_anywhere(tmp_path, monkeypatch, run_main):
    monkeypatch.chdir(tmp_path)
    code, text, err = run_main(["list"])
    assert code == 0 and "dmpc-distributed-small" in text and "fig5-12" in text and "quad-8" in text
    code, text, err = run_main(["run", "quad-4", "--set", "duration=0.2", "--no-plots", "--no-report", "-q"])
    assert code == 0 and text.strip() == "runs/quad-4" and (tmp_path / "runs" / "quad-4" / "metrics.json").exists()
    code, _, err = run_main(["run", "nope"])
    assert code == 2 and "nope: no such file, nor a shipped scenario (shipped: dmpc-baseline," in err


class _NotDask:
    """A TCP server on loopback that answers like a web server (``garbage``) or never answers."""

    def __init__(self, garbage: bool):
        self.server = socket.create_server(("127.0.0.1", 0))
        self.port, self.garbage, self.done = self.server.getsockname()[1], garbage, threading.Event()
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self):
        self.server.settimeout(0.2)
        held = []
        while not self.done.is_set():
            try:
                connection, _ = self.server.accept()
            except OSError:
                continue
            held.append(connection)
            if self.garbage:
                connection.sendall(b"HTTP/1.1 200 OK\r\nContent-Length: 5\r\n\r\nhello" * 50)
        for connection in held:
            connection.close()
        self.server.close()


@pytest.mark.timeout(120)
@pytest.mark.parametrize("garbage", [True, False], ids=["answers garbage", "never answers"])
def test_a_scheduler_address_that_is_no_dask_scheduler_is_refused_and_writes_nothing(garbage, tmp_path, run_main):
    server = _NotDask(garbage)
    try:
        code, _, err = run_main(["sweep", "fig5-12", "--trials", "1", "--scheduler", f"tcp://127.0.0.1:{server.port}",
                                 "--out", str(tmp_path / "out")])
    finally:
        server.done.set()
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and "something listens there, but not a dask scheduler" in lines[0], err
    assert not (tmp_path / "out").exists()


def test_the_world_says_whom_it_waits_for(monkeypatch, run_main, tmp_path):
    from curvetrack.swarm import world
    from curvetrack.swarm.bus import free_port

    monkeypatch.setattr(world, "WAITING_NOTE_S", 0.3)
    code, _, err = run_main(["world", "dmpc-distributed-small", "--listen", f"tcp/127.0.0.1:{free_port()}",
                             "--set", "robots.count=3", "--wait", "1.5", "--out", str(tmp_path / "out")])
    lines = err.strip().splitlines()
    assert code == 2 and "world: 0 of 3 agents ready; waiting for agents 0, 1, 2 to appear" in err
    assert lines[-1] == "curvetrack: error: --wait: only 0 of 3 agents were ready within 1.5 s (0 appeared)"
    assert not (tmp_path / "out").exists()
