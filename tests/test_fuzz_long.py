"""The suite's long mode (``SPLINENAV_LONG=1 pytest tests/test_fuzz_long.py -s``): the fuzz runs at 10,000
messages and more, in-process and against a daemon process; off by default (minutes, not seconds).

Same oracles as ``test_service_fuzz`` / ``test_service_fuzz_daemon``: every message refused with a code its case
allows, the world unchanged (or equal to the valid updates' alone), every refusal counted by the daemon and in
its recording; and here also the daemon's resident memory and recording size per message (``-s`` prints them).
"""

from __future__ import annotations

import os
import time
from collections import Counter
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from schemas import ErrorCode
from service.recording.recorder import read_recording
from service.server.engine import MapEngine
from tests import test_service_fuzz as fuzz
from tests.adversarial import any_bad, dump, valid_body
from tests.service_support import TWO_WAYS, DaemonProcess
from tests.test_service_fuzz_daemon import bad_publications

LONG = os.environ.get("SPLINENAV_LONG") == "1"
N = int(os.environ.get("SPLINENAV_FUZZ_N", "10000"))
pytestmark = pytest.mark.skipif(not LONG, reason="long mode: set SPLINENAV_LONG=1")


@pytest.fixture(scope="module")
def engine() -> MapEngine:
    engine = fuzz.new_engine()
    fuzz.feed(engine, "goal", dump(valid_body("goal")))
    return engine


def test_ten_thousand_single_bad_messages_in_process(engine: MapEngine) -> None:
    seen: Counter = Counter()

    @settings(max_examples=N, deadline=None, suppress_health_check=list(HealthCheck), database=None)
    @given(case=any_bad)
    def run(case: fuzz.Case) -> None:
        kind, payload, codes = case
        before = fuzz.state(engine), engine.status().robots
        got = fuzz.feed(engine, kind, payload)
        assert isinstance(got, ErrorCode) and got in codes, (kind, payload[:200], got)
        assert (fuzz.state(engine), engine.status().robots) == before
        seen[got.value] += 1

    t0 = time.perf_counter()
    run()
    print(f"\nlong fuzz in-process: {sum(seen.values())} bad messages in {time.perf_counter() - t0:.1f} s, "
          f"codes {dict(seen)}")
    assert sum(seen.values()) >= N * 0.9  # hypothesis may stop early on exhausted strategies; it did not here


def test_a_thousand_mixed_streams_in_process() -> None:
    inner = fuzz.test_a_stream_of_good_and_bad_messages_leaves_the_world_of_the_good_ones.hypothesis.inner_test
    runs = max(1, N // 10)
    t0 = time.perf_counter()
    settings(max_examples=runs, deadline=None, database=None)(given(data=st.data())(inner))()
    print(f"\nlong fuzz streams: {runs} streams of 4-16 messages in {time.perf_counter() - t0:.1f} s")


def _rss_kb(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    return 0


@pytest.mark.timeout(1800)
def test_ten_thousand_bad_publications_at_a_daemon(tmp_path: Path) -> None:
    daemon = DaemonProcess(tmp_path, map_name="fz").start()
    rounds = max(1, N // 20)
    try:
        with daemon.client() as c:
            before = c.status()
            rss0 = _rss_kb(daemon.proc.pid)
            t0 = time.perf_counter()
            sent = [m for n in range(rounds) for m in bad_publications(c.keys, n)]
            deadline = time.monotonic() + 1500
            counted = 0
            rss = []  # at each quarter: a leak grows on, an allocator's high-water mark levels off
            for k, (key, payload, _) in enumerate(sent, 1):
                if k % max(1, len(sent) // 4) == 0:
                    rss.append(_rss_kb(daemon.proc.pid) / 1024)
                c.put_raw(key, payload)
                while k % 20 == 0 or k == len(sent):  # in bursts: each refused before the next
                    if (counted := c.status().timings.errors - before.timings.errors) >= k:
                        break
                    assert time.monotonic() < deadline, f"{counted} of {k} refused"
                    time.sleep(0.01)
            took = time.perf_counter() - t0
            rss1 = _rss_kb(daemon.proc.pid)
            assert counted == len(sent)
            # after the first quarter's high-water mark: a client's robot keys cost the daemon nothing that stays
            # (it was 1.2 kB per message while the client kept a declared publisher per key)
            assert (rss1 - rss[0] * 1024) * 1024 / (len(sent) * 3 / 4) < 400, rss
            after = c.status()
            assert (after.revision, after.circles, after.robots) == (before.revision, before.circles, [])
            assert after.circles == len(TWO_WAYS["circles"])
        assert daemon.proc.poll() is None
    finally:
        code = daemon.terminate()
    assert code == 0 and "Traceback" not in "".join(daemon.output)
    recording = read_recording(daemon.recording)
    recorded = Counter(m.data["code"] for m in recording.messages if m.schema == "ErrorMessage")
    assert recorded == Counter(code.value for _, _, code in sent)
    topics = {m.topic for m in recording.messages}
    assert len(topics) < 12, sorted(topics)[:20]  # thousands of robot keys, no channel each
    size = daemon.recording.stat().st_size
    print(f"\nlong fuzz daemon: {len(sent)} bad publications, all refused with their codes, in {took:.1f} s; "
          f"daemon RSS {rss0 / 1024:.1f} -> {rss1 / 1024:.1f} MB ({(rss1 - rss0) * 1024 / len(sent):.0f} bytes per "
          f"message; by quarter {', '.join(f'{x:.1f}' for x in rss)} MB); "
          f"recording {size / 1e6:.1f} MB ({size / len(sent):.0f} bytes per message), {len(topics)} topics")
