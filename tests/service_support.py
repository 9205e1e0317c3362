"""The daemon as a separate process on a free loopback port, for the service tests."""

from __future__ import annotations

import json
import os
import queue
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from service.wire.zconfig import free_port

REPO = Path(__file__).resolve().parents[1]

TWO_WAYS = {
    "name": "two_ways",
    "description": "one big circle in the middle: a path passes above or below it",
    "bounds": [0.0, 0.0, 20.0, 10.0],
    "robot_radius": 0.3,
    "circles": [[10.0, 5.0, 1.5], [4.0, 2.0, 0.6], [15.0, 8.0, 0.6]],
    "start": [1.0, 5.0],
    "goal": [19.0, 5.5],
}
SCALE = (20.0**2 + 10.0**2) ** 0.5


class DaemonProcess:
    """``python -m service.cli.main serve`` in a subprocess; ``start()`` returns once it printed its ready line."""

    def __init__(self, tmp: Path, *, map_name: str = "t", scene: dict | None = None, record: bool = True,
                 extra: tuple[str, ...] = ()) -> None:
        self.port = free_port()
        self.endpoint = f"tcp/127.0.0.1:{self.port}"
        self.map = map_name
        self.scene_path = tmp / f"{map_name}-scene.json"
        self.scene_path.write_text(json.dumps(scene or TWO_WAYS), encoding="utf-8")
        self.recording = tmp / f"{map_name}-{self.port}.mcap" if record else None
        self.argv = [sys.executable, "-m", "service.cli", "serve", "--map", f"{map_name}={self.scene_path}",
                     "--listen", self.endpoint, "--record", str(self.recording) if record else "off", *extra]
        self.proc: subprocess.Popen | None = None
        self.lines: queue.Queue[str] = queue.Queue()
        self.output: list[str] = []

    def start(self, timeout: float = 30.0) -> DaemonProcess:
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        self.proc = subprocess.Popen(self.argv, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     text=True, env=env)
        threading.Thread(target=self._pump, daemon=True).start()
        deadline = time.monotonic() + timeout
        while True:
            try:
                line = self.lines.get(timeout=max(0.01, deadline - time.monotonic()))
            except queue.Empty as exc:
                self.kill()
                raise RuntimeError(f"daemon did not start:\n{''.join(self.output)}") from exc
            if "splinenav serve: ready" in line:  # not "Address already in use"
                return self

    def _pump(self) -> None:
        assert self.proc is not None and self.proc.stdout is not None
        for line in self.proc.stdout:
            self.output.append(line)
            self.lines.put(line)

    def terminate(self, timeout: float = 20.0) -> int:
        assert self.proc is not None
        self.proc.send_signal(signal.SIGTERM)
        return self.proc.wait(timeout)

    def kill(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(10)

    def client(self, **kw: object):  # noqa: ANN201 - service.client.Client
        from service.client import Client

        return Client(self.map, [self.endpoint], timeout=kw.pop("timeout", 20.0), **kw)  # type: ignore[arg-type]
