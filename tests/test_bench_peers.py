"""``splinenav bench peers --peers``: OMPL rows, the references in every row, success judged by the exact check.

OMPL is an optional extra: the tests that run it skip with the install hint when it is missing; the rest
(the validity checker's guarantee, the curvature measure, ``--peers none``) run everywhere.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planner_core.world.obstacles import World
from service.bench.path_metrics import max_curvature
from service.bench.peers import RESOLUTION, CircleChecker, PeerUnavailable
from service.cli.main import main
from tests.scenes import small_scene

ROW_KEYS = {"scene", "planner", "success", "cold_ms", "warm_ms", "length_ratio", "min_clearance", "max_curvature",
            "curvature_continuous", "classes", "optimum_length", "max_clearance"}

SCENE = small_scene("peers")
ang = np.linspace(0, 2 * np.pi, 14, endpoint=False)
WALLED_IN = {**SCENE, "name": "walled_in", "expect": "no_path", "goal": [15.0, 5.0],
             "circles": np.column_stack((15 + 2.6 * np.cos(ang), 5 + 2.6 * np.sin(ang), np.full(14, 0.9))).tolist(),
             "params": {"time_budget_s": 0.3}}


def ompl_or_skip() -> None:
    try:
        from service.bench.peers import load_ompl

        load_ompl()
    except PeerUnavailable as exc:
        pytest.skip(str(exc))


def write(tmp_path: Path, scene: dict) -> Path:
    path = tmp_path / f"{scene['name']}.json"
    path.write_text(json.dumps(scene), encoding="utf-8")
    return path


def bench_rows(tmp_path: Path, capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[list[dict], str]:
    out = tmp_path / "rows.json"
    assert main(["bench", "peers", *argv, "--out", str(out)]) == 0
    return json.loads(out.read_text()), capsys.readouterr().out


def test_ompl_rows_on_a_reachable_scene(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    ompl_or_skip()
    rows, table = bench_rows(tmp_path, capsys, str(write(tmp_path, SCENE)), "--peers", "ompl", "--repeat", "1",
                             "--methods", "smart", "--plot", str(tmp_path / "figs"))
    by_planner = {r["planner"]: r for r in rows}
    assert set(by_planner) == {"splinenav-smart", "ompl-rrtconnect", "ompl-rrtstar"}
    for row in rows:
        assert row.keys() >= ROW_KEYS
        assert row["scene"] == "peers" and row["success"] == 1.0
        assert row["length_ratio"] >= 1 - 1e-9  # nobody beats the exact optimum
        assert row["min_clearance"] >= 0 and row["max_clearance"] > 0
    for name in ("ompl-rrtconnect", "ompl-rrtstar"):
        assert by_planner[name]["cold_ms"] == by_planner[name]["warm_ms"]
        assert by_planner[name]["curvature_continuous"] is False and by_planner[name]["classes"] is None
    ours = by_planner["splinenav-smart"]
    assert ours["curvature_continuous"] is True and ours["classes"] >= 1
    assert rows[0]["optimum_length"] > math.dist(SCENE["start"], SCENE["goal"])
    assert "ompl-rrtconnect" in table and "optimum length" in table
    assert (tmp_path / "figs" / "peers.png").stat().st_size > 0


def test_unreachable_goal_is_a_success_only_as_no_path(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    ompl_or_skip()
    rows, _ = bench_rows(tmp_path, capsys, str(write(tmp_path, WALLED_IN)), "--peers", "ompl", "--repeat", "1",
                         "--methods", "smart")
    by_planner = {r["planner"]: r for r in rows}
    assert by_planner["splinenav-smart"]["success"] == 1.0
    assert by_planner["ompl-rrtconnect"]["success"] == 1.0  # it gave up: the right answer, found by timeout
    # (how long it searched before giving up is a timing: service/bench/timing.py, not an assert here)
    assert all(r["optimum_length"] is None and r["length_ratio"] is None for r in rows)


def test_same_seed_same_ompl_path() -> None:
    ompl_or_skip()
    from service.bench.peers import run_ompl

    world = World(np.asarray(SCENE["circles"]), np.asarray(SCENE["bounds"]), SCENE["robot_radius"])
    runs = [run_ompl(world, np.array(SCENE["start"]), np.array(SCENE["goal"]), "ompl-rrtconnect", seed, 2.0)
            for seed in (3, 3, 4)]
    assert np.array_equal(runs[0].path, runs[1].path)
    assert not np.array_equal(runs[0].path, runs[2].path)


def test_missing_ompl_is_an_input_error(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                        monkeypatch: pytest.MonkeyPatch) -> None:
    import service.bench.peers as peers

    def unavailable():  # noqa: ANN202
        raise PeerUnavailable("OMPL is not importable (test); install the extra: pip install -e '.[bench]'")

    monkeypatch.setattr(peers, "load_ompl", unavailable)
    assert main(["bench", "peers", str(write(tmp_path, SCENE)), "--peers", "ompl", "--repeat", "1"]) == 2
    assert ".[bench]" in capsys.readouterr().err


def test_peers_none_and_weights(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rows, _ = bench_rows(tmp_path, capsys, str(write(tmp_path, SCENE)), "--peers", "none", "--repeat", "1",
                         "--methods", "smart", "--weights", "1,0.1,5,0")
    assert [r["planner"] for r in rows] == ["splinenav-smart"]
    assert rows[0]["success"] == 1.0 and rows[0]["length_ratio"] < 1.05  # length-heavy weights
    with pytest.raises(SystemExit) as refused:  # the figures of every planner's path belong to `bench peers`
        main(["bench", "methods", str(write(tmp_path, SCENE)), "--plot", str(tmp_path)])
    assert refused.value.code == 2


@settings(max_examples=300, deadline=None)
@given(st.integers(0, 2), st.floats(0.0, 2 * np.pi), st.floats(1e-6, 0.05), st.floats(0.0, 1.0))
def test_checked_states_delta_apart_never_straddle_a_circle(k: int, where: float, out: float, frac: float) -> None:
    """The checker's margin makes OMPL's discrete motion check exact: two valid states at most delta apart
    are joined by a segment that keeps the robot radius from every circle. The states are the ends of a chord
    of length up to delta just outside an inflated circle, where a plain ``|p - c| >= R`` check would let the
    chord dip in."""
    world = World(np.asarray(SCENE["circles"]), np.asarray(SCENE["bounds"]), SCENE["robot_radius"])
    delta = RESOLUTION * world.robot_radius
    check = CircleChecker(world, delta)
    x, y, r = world.circles[k]
    dist = r + world.robot_radius + out * delta
    half = math.asin(min(1.0, frac * delta / (2 * dist)))
    a, b = (np.array([x + dist * math.cos(where + s * half), y + dist * math.sin(where + s * half)]) for s in (-1, 1))
    if check(a) and check(b):
        assert world.segment_clearance(a[None], b[None])[0] >= world.robot_radius
    need = np.sqrt((world.circles[:, 2] + world.robot_radius) ** 2 + delta**2 / 4)
    assert check(b) == bool(np.all(np.hypot(*(world.circles[:, :2] - b).T) >= need))


@pytest.mark.parametrize("points", [50, 400])
def test_curvature_does_not_depend_on_sampling(points: int) -> None:
    rho, rr = 4.0, 0.5
    t = np.linspace(0, np.pi, points)
    arc = np.column_stack((rho * np.cos(t), rho * np.sin(t)))
    assert max_curvature(arc, rr) == pytest.approx(1 / rho, rel=0.1)
    # A kink of 90 degrees reads as (pi / 2) / window however finely its legs are sampled.
    legs = np.r_[np.column_stack((np.linspace(-5, 0, points), np.zeros(points))),
                 np.column_stack((np.zeros(points), np.linspace(0, 5, points)))[1:]]
    assert max_curvature(legs, rr) == pytest.approx(np.pi / 2 / rr, rel=1e-9)
    assert max_curvature(np.array([[0.0, 0.0], [1.0, 1.0], [3.0, 3.0]]), rr) == 0.0


def test_bench_generated_family_table_and_json(tmp_path, capsys):
    """``bench --generated N --peers none``: one row per family and an ``all`` row, every world judged against
    the exact reference; the JSON has the family rows and the per-world rows."""
    out = tmp_path / "gen.json"
    assert main(["bench", "peers", "--generated", "5", "--repeat", "1", "--peers", "none", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "generated worlds: 5" in text and "splinenav-smart" in text
    data = json.loads(out.read_text())
    fams = {r["family"] for r in data["families"]}
    assert fams == {"building", "serpentine", "l_corridor", "spiral", "mixed", "all"}
    (total,) = [r for r in data["families"] if r["family"] == "all"]
    assert total["worlds"] == 5 and 0.0 <= total["success"] <= 1.0
    assert len(data["worlds"]) == 5 and all(r["expect"] in ("path", "no_path") for r in data["worlds"])
    assert main(["bench", "peers", "--generated", "0"]) != 0
