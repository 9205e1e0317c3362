"""``splinenav serve`` in a subprocess on a free loopback port, for the benchmarks that drive a real daemon.

Its output goes to a log file, not a pipe: a pipe nobody reads would block the daemon once full.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from schemas import Scenario
from service.wire.zconfig import free_port

REPO = Path(__file__).resolve().parents[2]


class ServeProcess:
    """A daemon serving ``scenario`` as map ``map_name``, recording into ``workdir/recording``.

    ``fresh`` starts from the scenario (no restore from an earlier recording in that directory); ``extra`` are
    more ``serve`` options; ``repo`` another checkout whose daemon to run (a before/after benchmark). The
    constructor returns once the daemon is ready (``start_s`` after its spawn:
    with a restore, the restart time). Use as a context manager, or call ``stop``.
    """

    def __init__(self, scenario: Scenario, workdir: Path, map_name: str, *, fresh: bool = True,
                 extra: Sequence[str] = (), log: str = "serve.log", timeout: float = 60.0,
                 repo: Path | None = None) -> None:
        workdir.mkdir(parents=True, exist_ok=True)
        scene = workdir / "scene.json"
        scene.write_text(scenario.model_dump_json(), encoding="utf-8")
        self.record_dir = workdir / "recording"
        self.log = workdir / log
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        argv = [sys.executable, "-m", "service.cli", "serve", "--map", f"{map_name}={scene}", "--listen",
                self.endpoint, "--record", str(self.record_dir), *(["--fresh"] if fresh else []), *extra]
        t0 = time.perf_counter()
        with open(self.log, "wb") as out:
            env = {**os.environ, "PYTHONUNBUFFERED": "1", **({"PYTHONPATH": str(repo)} if repo else {})}
            self.proc = subprocess.Popen(argv, cwd=repo or REPO, stdout=out, stderr=subprocess.STDOUT, env=env)
        deadline = time.monotonic() + timeout
        while "splinenav serve: ready" not in self.output():
            if self.proc.poll() is not None or time.monotonic() > deadline:
                self.stop()
                raise RuntimeError(f"the daemon did not start:\n{self.output()}")
            time.sleep(0.05)
        self.start_s = time.perf_counter() - t0

    def __enter__(self) -> ServeProcess:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def output(self) -> str:
        return self.log.read_text(encoding="utf-8", errors="replace") if self.log.exists() else ""

    def stop(self, timeout: float = 60.0) -> None:
        """SIGTERM (the worker finishes its job, the recording gets its footer); SIGKILL after ``timeout``."""
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(10)

    def cpu_s(self) -> float | None:
        """CPU seconds the daemon used so far (Linux /proc; None elsewhere)."""
        try:
            fields = Path(f"/proc/{self.proc.pid}/stat").read_text().rsplit(")", 1)[1].split()
        except (OSError, IndexError):
            return None
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")

    def recording(self) -> Path | None:
        """The newest recording file of the directory (the daemon's own, once it has started)."""
        files = sorted(self.record_dir.glob("*.mcap"))
        return files[-1] if files else None
