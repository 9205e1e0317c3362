"""Memory and file bytes per applied input of the recorder, as the daemon writes it (``python -m
service.bench.recorder``): per input, the input on its kind's channel, its ``AppliedInput`` and a path
update, then a flush (the daemon flushes before an input's effect is visible); then the time to read the file
back. ``--legacy FILE`` measures another ``recorder.py`` (e.g. the one before the bounded writer) the same way."""

from __future__ import annotations

import argparse
import gc
import importlib.util
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path
from types import ModuleType

from schemas import AppliedInput, PathUpdate, PlanStatus, PoseUpdate
from service.bench import emit_rows, standalone


def _load(path: Path | None) -> ModuleType:
    if path is None:
        import service.recording.recorder as module

        return module
    spec = importlib.util.spec_from_file_location("legacy_recorder", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules["legacy_recorder"] = module  # dataclasses look their module up
    spec.loader.exec_module(module)  # type: ignore[union-attr]
    return module


def measure(n: int, module: ModuleType, robots: int = 32, distinct_keys: bool = False) -> dict[str, float]:
    """Traced memory growth and file bytes per input over ``n`` inputs (after a warm-up of 200)."""
    with tempfile.TemporaryDirectory() as tmp:
        rec = module.Recorder(Path(tmp) / "bench.mcap", flush_s=3600.0)
        path = PathUpdate(map="m", robot_id="r0", status=PlanStatus.OK, path=[(float(i), 1.0) for i in range(40)],
                          reason="pose",
                          revision=1)

        def one(i: int) -> None:
            rid = f"r{i}" if distinct_keys else f"r{i % robots}"
            key = f"splinenav/m/robots/{rid}/pose"
            topic = key if getattr(module, "segment_path", None) is None else "splinenav/m/inputs/pose"
            rec.write(topic, PoseUpdate(pose=(float(i), 1.0)), sequence=i + 1)
            rec.write("splinenav/m/applied", AppliedInput(map="m", rx=i + 1, topic=key, kind="pose", robot_id=rid,
                                                          outcome="applied"))
            if not distinct_keys:
                rec.write(f"splinenav/m/robots/{rid}/path", path)
            rec.flush()

        for i in range(200):
            one(i)
        gc.collect()
        tracemalloc.start()
        base = tracemalloc.get_traced_memory()[0]
        size0 = sum(p.stat().st_size for p in Path(tmp).glob("*.mcap"))
        for i in range(200, 200 + n):
            one(i)
        gc.collect()
        grown = tracemalloc.get_traced_memory()[0] - base
        tracemalloc.stop()
        size = sum(p.stat().st_size for p in Path(tmp).glob("*.mcap")) - size0
        rec.close()
        t0 = time.perf_counter()
        messages = len(module.read_recording(rec.path).messages)  # what a restart or replay reads first
        read_s = time.perf_counter() - t0
    return {"inputs": n, "memory_bytes_per_input": grown / n, "file_bytes_per_input": size / n,
            "read_s": read_s, "messages_read": messages}


def _arguments(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    p.add_argument("-n", type=int, default=20000, help="inputs (20000)")
    p.add_argument("--legacy", type=Path, help="another recorder.py to measure the same way")
    p.add_argument("--distinct-keys", action="store_true", help="every input from another robot id")
    return p


def add_parser(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    """``splinenav bench recorder`` (also ``python -m service.bench.recorder``); prints JSON lines."""
    p = sub.add_parser("recorder", parents=[common], help="the recorder's memory and file size per input",
                       description=__doc__)
    _arguments(p).set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    rows = [{"recorder": str(args.legacy or "service/recording/recorder.py"),
             **measure(args.n, _load(args.legacy), distinct_keys=args.distinct_keys)}]
    return emit_rows(args, rows)


def main(argv: list[str] | None = None) -> int:
    return standalone(_arguments, _run, __doc__, argv)


if __name__ == "__main__":
    raise SystemExit(main())
