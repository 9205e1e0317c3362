"""The ``splinenav`` command end to end: exit codes, the result JSON, overrides, files it writes."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from schemas import CostWeights
from service.cli.main import main
from tests.scenes import small_scene

REPO = Path(__file__).parents[1]
RESULT_KEYS = {"status", "message", "method", "path", "via_points", "cost", "length", "min_clearance",
               "iterations", "evaluations", "time_ms"}
BENCH_KEYS = {"scene", "method", "optimizer", "status", "median_ms", "max_ms", "iterations", "evaluations",
              "length", "min_clearance", "graph_ms"}

SMALL = small_scene("small")


def write_scene(tmp_path: Path, name: str = "small", **changes: object) -> Path:
    path = tmp_path / f"{name}.json"
    path.write_text(json.dumps({**SMALL, "name": name, **changes}), encoding="utf-8")
    return path


@pytest.fixture
def small(tmp_path: Path) -> Path:
    return write_scene(tmp_path)


def run_json(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, dict]:
    code = main([*argv, "--json"])
    return code, json.loads(capsys.readouterr().out)


def near(a: object, b: object) -> bool:
    """Points equal up to a tolerance relative to the scene's size."""
    diag = math.hypot(SMALL["bounds"][2] - SMALL["bounds"][0], SMALL["bounds"][3] - SMALL["bounds"][1])
    return float(np.linalg.norm(np.subtract(a, b))) <= 1e-9 * diag


def test_plan_json_ok(small: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, result = run_json(capsys, "plan", str(small))
    assert code == 0
    assert result.keys() >= RESULT_KEYS
    assert result["status"] == "OK" and result["method"] == "smart"
    assert set(result["cost"]) >= {"T", "R", "L", "A", "total"}
    assert len(result["path"]) >= 2
    assert near(result["path"][0], SMALL["start"]) and near(result["path"][-1], SMALL["goal"])
    assert result["min_clearance"] >= 0
    straight = math.dist(SMALL["start"], SMALL["goal"])
    assert result["length"] >= straight * (1 - 1e-9)
    assert result["iterations"] >= 1 and result["evaluations"] >= result["iterations"]
    assert result["time_ms"] > 0


def test_plan_summary_without_json(small: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["plan", str(small)]) == 0
    out = capsys.readouterr().out
    assert out.startswith("small: OK (smart)")
    for word in ("length", "min clearance", "iterations", "evaluations", "time"):
        assert word in out


def test_start_occupied_exits_1(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    scene = write_scene(tmp_path, "occupied", start=[10.0, 5.0], expect="start_occupied")
    code, result = run_json(capsys, "plan", str(scene))
    assert code == 1
    assert result["status"] == "START_OCCUPIED"
    assert result["path"] == []
    assert result["message"]


@pytest.mark.parametrize(
    ("content", "reason"),
    [
        ('{"bounds": [0, 0, 1', "not valid JSON"),
        (json.dumps({**SMALL, "circles": [[1.0, 1.0, -2.0]]}), "circles.0: circle radius must be > 0"),
        (json.dumps({**SMALL, "bounds": [5.0, 0.0, 1.0, 10.0]}), "bounds: bounds must be"),
        (json.dumps({**SMALL, "start": [1.0, 2.0, 3.0]}), "start: Tuple should have at most 2 items"),
        (json.dumps({**SMALL, "events": [{"op": "fly", "id": "0"}]}), "events.0: Input tag 'fly'"),
    ],
)
def test_invalid_file_exits_2_with_reason(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], content: str, reason: str
) -> None:
    path = tmp_path / "bad.json"
    path.write_text(content, encoding="utf-8")
    assert main(["plan", str(path), "--json"]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert str(path) in captured.err and reason in captured.err
    assert "errors.pydantic.dev" not in captured.err  # readable, not pydantic's dump


def test_missing_file_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["plan", str(tmp_path / "nope.json")]) == 2
    assert "nope.json" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("flags", "reason"),
    [
        (["--weights", "1,2"], "--weights"),
        (["--weights", "1,2,-3,4"], "g3"),
        (["--alpha", "-1"], "alpha"),
        (["--alpha", "far"], "--alpha"),
    ],
)
def test_bad_flags_exit_2(small: Path, capsys: pytest.CaptureFixture[str], flags: list[str], reason: str) -> None:
    assert main(["plan", str(small), *flags]) == 2
    assert reason in capsys.readouterr().err


def test_weights_override_takes_effect(small: Path, capsys: pytest.CaptureFixture[str]) -> None:
    g = (2.0, 0.5, 3.0, 1.0)
    code, result = run_json(capsys, "plan", str(small), "--weights", ",".join(map(str, g)), "--alpha", "2")
    assert code == 0
    c = result["cost"]
    expected = g[0] * c["T"] + g[1] * c["R"] + g[2] * c["L"] + g[3] * c["A"]
    assert math.isclose(c["total"], expected, rel_tol=1e-9)
    _, default = run_json(capsys, "plan", str(small), "--alpha", "2")
    d, g0 = default["cost"], CostWeights().as_tuple()  # without the flag: the model's defaults
    assert g0 != g
    assert math.isclose(d["total"], g0[0] * d["T"] + g0[1] * d["R"] + g0[2] * d["L"] + g0[3] * d["A"], rel_tol=1e-9)


def test_alpha_from_scene_and_override(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with_alpha = write_scene(tmp_path, "alpha", params={"alpha": 3.0})
    _, scene_default = run_json(capsys, "plan", str(with_alpha))
    assert scene_default["cost"]["A"] > 0  # the scene's params are the defaults
    _, disabled = run_json(capsys, "plan", str(with_alpha), "--alpha", "none")
    assert disabled["cost"]["A"] == 0  # the flag overrides them
    _, plain = run_json(capsys, "plan", str(write_scene(tmp_path)))
    _, overridden = run_json(capsys, "plan", str(write_scene(tmp_path)), "--alpha", "3")
    assert plain["cost"]["A"] == 0 and overridden["cost"]["A"] > 0


def test_method_override(small: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, result = run_json(capsys, "plan", str(small), "--method", "original", "--optimizer", "nelder-mead")
    assert result["method"] == "original"
    assert code == (0 if result["status"] == "OK" else 1)


def test_out_writes_the_same_json(small: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "result.json"
    code, printed = run_json(capsys, "plan", str(small), "--out", str(out))
    assert code == 0
    assert json.loads(out.read_text()) == printed


@pytest.mark.parametrize("scene_changes", [{}, {"start": [10.0, 5.0]}], ids=["ok", "start_occupied"])
def test_plot_writes_png(tmp_path: Path, capsys: pytest.CaptureFixture[str], scene_changes: dict) -> None:
    scene = write_scene(tmp_path, **scene_changes)
    fig = tmp_path / "fig" / "plan.png"
    main(["plan", str(scene), "--plot", str(fig)])
    capsys.readouterr()
    data = fig.read_bytes()
    assert data.startswith(b"\x89PNG\r\n\x1a\n") and len(data) > 10_000


def test_schemas_out(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["schemas", "--out", str(tmp_path / "js")]) == 0
    files = {p.stem: json.loads(p.read_text()) for p in (tmp_path / "js").glob("*.json")}
    assert {"Scenario", "PlanResult", "PlannerParams", "CostWeights", "CostTerms"} <= files.keys()
    assert "Bounds" not in files  # a type alias, not a model
    assert {"bounds", "circles", "start", "goal"} <= files["Scenario"]["properties"].keys()
    assert "status" in files["PlanResult"]["required"]


def test_bench_json(small: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "bench.json"
    assert main(["bench", "methods", str(small), "--repeat", "1", "--out", str(out)]) == 0
    table = capsys.readouterr().out
    assert "small" in table and "voronoi graph build" in table and "median_ms" in table
    rows = json.loads(out.read_text())
    pairs = {(r["method"], r["optimizer"]) for r in rows}
    assert pairs == {(m, o) for m in ("original", "smart") for o in ("gradient", "nelder-mead")}
    for row in rows:
        assert set(row) == BENCH_KEYS
        assert row["scene"] == "small"
        assert 0 < row["median_ms"] <= row["max_ms"]
        assert row["graph_ms"] > 0
    assert rows[1]["status"] == "OK"


def test_bench_directory_and_bad_method(small: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bench", "methods", str(small.parent), "--methods", "smart,magic"]) == 2
    assert "--methods" in capsys.readouterr().err


def test_subprocess_module_entry(small: Path) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "service.cli", "plan", str(small), "--json"],
        cwd=REPO, capture_output=True, text=True, timeout=120, check=False,
    )
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["status"] == "OK"


def test_subprocess_usage_error_exits_2() -> None:
    proc = subprocess.run([sys.executable, "-m", "service.cli", "plan"], cwd=REPO, capture_output=True, text=True,
                          timeout=60, check=False)
    assert proc.returncode == 2 and "scene" in proc.stderr


def test_bare_command_prints_help(capsys: pytest.CaptureFixture[str]) -> None:
    assert main([]) == 0
    out = capsys.readouterr().out
    assert out.startswith("usage: splinenav") and "plan" in out and "serve" in out


def test_version(capsys: pytest.CaptureFixture[str]) -> None:
    from importlib.metadata import version

    with pytest.raises(SystemExit) as done:
        main(["--version"])
    assert done.value.code == 0
    assert capsys.readouterr().out.strip() == f"splinenav {version('splinenav')}"


def test_plan_message_counts_agree(small: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The summary's iteration count and the message's must not contradict each other."""
    main(["plan", str(small), "--json"])
    result = json.loads(capsys.readouterr().out)
    chosen = result["candidates"][result["chosen"]]
    assert result["iterations"] == sum(c["iterations"] for c in result["candidates"])
    assert f"after {chosen['iterations']} iteration(s) of the chosen class" in result["message"]
    assert f"{result['iterations']} iterations in all" in result["message"]
