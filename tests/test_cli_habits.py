"""One habit for every command: ``--json`` prints the result JSON on stdout (and nothing else there),
``--out FILE`` writes the same JSON, neither prints a person's summary; progress bars go to stderr and only
when it is a terminal."""

from __future__ import annotations

import io
import json
from pathlib import Path

import pytest

from schemas import PlannerParams
from service.cli.main import build_parser, main
from service.views.progress import progress_bar
from tests.scenes import small_scene
from tests.service_support import TWO_WAYS, DaemonProcess

FAST = PlannerParams(homotopies=2, max_knots=2, max_nm_iterations=60)


@pytest.fixture
def small(tmp_path: Path) -> Path:
    path = tmp_path / "small.json"
    path.write_text(json.dumps({**small_scene("small"), "name": "small"}), encoding="utf-8")
    return path


def test_every_command_with_a_result_takes_json_and_out() -> None:
    """The parser itself: --json is a flag (never a file name) and --out names the file, on every command
    that has a result (schemas writes a directory of files; serve and demo run)."""
    parser = build_parser()
    commands = parser._subparsers._group_actions[0].choices  # noqa: SLF001 - argparse keeps them there
    benchmarks = commands["bench"]._subparsers._group_actions[0].choices  # noqa: SLF001
    with_results = [commands[name] for name in ("plan", "query", "status", "send-obstacles", "replay")]
    for name, command in [(c.prog, c) for c in with_results] + [(b.prog, b) for b in benchmarks.values()]:
        options = {a.dest: a for a in command._actions}
        assert options["json"].nargs == 0 and options["json"].const is True, name
        assert "out" in options and options["out"].nargs is None, name


def test_bench_json_prints_only_json_and_out_writes_it(small: Path, tmp_path: Path,
                                                        capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "rows.json"
    assert main(["bench", "methods", str(small), "--repeat", "1", "--methods", "smart", "--optimizers", "gradient",
                 "--json", "--out", str(out)]) == 0
    printed = capsys.readouterr()
    rows = json.loads(printed.out)  # stdout is exactly the JSON
    assert rows == json.loads(out.read_text()) and rows[0]["scene"] == "small"
    assert main(["bench", "methods", str(small), "--repeat", "1", "--methods", "smart",
                 "--optimizers", "gradient"]) == 0
    with pytest.raises(json.JSONDecodeError):
        json.loads(capsys.readouterr().out)  # without --json: the table


def test_client_commands_json_out_and_summaries(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    daemon = DaemonProcess(tmp_path).start()
    try:
        common = ["--map", daemon.map, "--connect", daemon.endpoint]
        with daemon.client() as robot:
            robot.declare_robot("r1")
            paths = robot.follow_paths("r1")
            robot.set_goal("r1", TWO_WAYS["start"], TWO_WAYS["goal"], params=FAST)
            paths.get(timeout=20)
            out = tmp_path / "status.json"
            assert main(["status", *common, "--json", "--out", str(out)]) == 0
            status = json.loads(capsys.readouterr().out)
            assert status == json.loads(out.read_text())
            assert status["live"]["robots"] == ["r1"] and len(status["live"]["daemons"]) == 1
            assert [r["robot_id"] for r in status["robots"]] == ["r1"]
            assert main(["status", *common]) == 0
            text = capsys.readouterr().out
            assert "live robots (liveliness tokens): r1" in text and status["live"]["daemons"][0] in text
        reply_file = tmp_path / "reply.json"
        assert main(["query", *common, "--start", "1,5", "--goal", "19,5.5", "--out", str(reply_file)]) == 0
        summary = capsys.readouterr().out
        reply = json.loads(reply_file.read_text())
        assert summary.startswith("OK") and f"{len(reply['path'])} path points" in summary
    finally:
        assert daemon.terminate() == 0
    report_file = tmp_path / "report.json"
    assert main(["replay", str(daemon.recording), "--json", "--out", str(report_file)]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report == json.loads(report_file.read_text()) and report["equal"] and report["inputs"] >= 1


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_progress_bars_only_on_a_terminal(monkeypatch: pytest.MonkeyPatch) -> None:
    pipe = io.StringIO()
    monkeypatch.setattr("sys.stderr", pipe)
    assert list(progress_bar(range(50), desc="work")) == list(range(50))
    assert pipe.getvalue() == ""  # not a terminal: quiet
    tty = _Terminal()
    monkeypatch.setattr("sys.stderr", tty)
    assert list(progress_bar(range(50), desc="work")) == list(range(50))
    assert "work" in tty.getvalue()
    assert list(progress_bar(range(5), enabled=False)) == list(range(5))
