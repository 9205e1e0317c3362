"""Recordings: memory bounded per input, rotation with restore across segments, damage reported as damage.

The oracles are mcap's own reader (chunk indexes, chunk records, message counts of an intact file) and the
inputs the tests sent; the recorder's reader is what is under test.
"""

from __future__ import annotations

import json
import random
import time
from pathlib import Path

import pytest
from mcap.data_stream import ReadDataStream
from mcap.reader import make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import breakup_chunk
from mcap.writer import Writer

import service.recording.recorder as recorder_module
from schemas import AddCircle, PoseUpdate
from service.bench.recorder import measure
from service.cli.main import main
from service.recording.recorder import NotARecording, Recorder, read_recording, run_of, run_segments
from service.replay import replay_file
from tests.test_service_restart import idle, on_dir_with, wait_status, world_and_goals


def test_memory_does_not_grow_with_the_inputs() -> None:
    """Each input flushed (one chunk each, as the daemon does): mcap's writer kept ~700 bytes per chunk."""
    out = measure(3000, recorder_module)
    assert out["memory_bytes_per_input"] < 16, out
    assert measure(3000, recorder_module, distinct_keys=True)["memory_bytes_per_input"] < 16


def test_rotation_writes_complete_segments_read_back_as_one_stream(tmp_path: Path) -> None:
    first = tmp_path / "run.mcap"
    rec = Recorder(first, chunk_size=512, rotate_bytes=6000)
    rec.add_metadata("splinenav", {"run": "test"})
    for i in range(400):
        rec.write(f"splinenav/m/inputs/pose{i % 3}", PoseUpdate(pose=(float(i), 1.0)), sequence=i + 1)
        if i % 7 == 0:
            rec.flush()
    rec.close()
    files = run_segments(first)
    assert files == rec.paths and len(files) >= 5
    total = 0
    for f in files:  # each segment is a finished MCAP on its own (mcap's reader, CRCs checked)
        with open(f, "rb") as fh:
            reader = make_reader(fh, validate_crcs=True)
            summary = reader.get_summary()
            assert summary is not None and summary.statistics.chunk_count == len(summary.chunk_indexes) > 0
            assert [m.name for m in reader.iter_metadata()] == ["splinenav"]
            total += sum(1 for _ in reader.iter_messages())
    assert total == 400
    back = read_recording(first)
    assert not back.truncated and not back.corrupt and back.files == files
    assert [m.sequence for m in back.messages] == list(range(1, 401))


def test_a_kept_run_deletes_only_segments_a_restart_no_longer_needs(tmp_path: Path) -> None:
    """``keep_segments``: nothing goes before a finished segment holds every restorable topic; then the oldest
    but the first go, and reading the run reports the gap."""
    with pytest.raises(ValueError):
        Recorder(tmp_path / "bad.mcap", keep_segments=2)
    first = tmp_path / "run.mcap"
    need = {"splinenav/m/checkpoint"}
    rec = Recorder(first, chunk_size=512, rotate_bytes=3000, keep_segments=3, restorable=lambda: need)
    for i in range(300):  # no checkpoint yet: every segment stays
        rec.write("splinenav/m/inputs/pose", PoseUpdate(pose=(float(i), 1.0)), sequence=i + 1)
    written = len(rec.paths)
    assert written >= 5 and not rec.deleted and all(p.exists() for p in rec.paths)
    for i in range(300, 600):  # a checkpoint in every segment from here on
        topic = "splinenav/m/checkpoint" if i % 20 == 0 else "splinenav/m/inputs/pose"
        rec.write(topic, PoseUpdate(pose=(float(i), 1.0)), sequence=i + 1)
    rec.close()
    on_disk = sorted(tmp_path.glob("run*.mcap"))
    assert rec.deleted and not any(p.exists() for p in rec.deleted)
    assert first.exists() and set(on_disk) == set(rec.paths) and 3 <= len(on_disk) <= 4, on_disk
    back = read_recording(first)
    assert back.files == run_segments(first) == rec.paths
    assert len(back.gaps) == 1 and "were deleted" in back.gaps[0][1]
    kept = [m.sequence for m in back.messages]
    assert kept == sorted(kept) and kept[-1] == 600 and len(kept) < 600  # the newest inputs, in order


def test_a_capped_daemon_run_restores_and_replays_from_its_newest_segments(tmp_path: Path) -> None:
    """A daemon rotating every 20 kB and keeping 4 segments, SIGKILLed after a goal, 40 updates, a pose and 150
    status queries (recorded: segments without any state input): old segments were deleted, the restart still
    has every circle the client sent, and the replay goes on from the first checkpoint after the gap without
    differences."""
    directory = tmp_path / "rec"
    updates = 40
    daemon = on_dir_with(tmp_path, directory, "--record-rotate-mb", "0.02", "--record-keep", "4",
                         "--checkpoint-after", "0.05")
    try:
        with daemon.client() as c:
            n0 = c.status().circles
            c.set_goal("a", (1.0, 5.0), (19.0, 5.5))
            # inputs on different keys are not ordered among themselves: the pose must not overtake its goal
            wait_status(c, lambda s: s.robots and s.robots[0].robot_id == "a")
            for k in range(updates):
                c.send_obstacles([AddCircle(op="add", id=f"rock-{k}", circle=(0.6 + 0.45 * k, 0.6, 0.2))])
            c.send_pose("a", (1.5, 5.0))
            before = wait_status(c, lambda s: s.revision == updates and idle(s) and s.robots
                                 and s.robots[0].pose is not None and tuple(s.robots[0].pose) == (1.5, 5.0))
            rotated = max(run_of(p)[1] for p in directory.glob("*.mcap"))  # the newest segment's index
            for _ in range(150):
                c.status()
        time.sleep(0.7)  # the background flush
    finally:
        daemon.kill()
    (first,) = [p for p in directory.glob("*.mcap") if "." not in p.name[:-5]]
    segments = run_segments(first)
    indexes = [run_of(p)[1] for p in segments]
    assert indexes[-1] > rotated + 2, (indexes, rotated)  # the status queries alone rotated it on
    assert len(segments) <= 5 and indexes[1] > 1, segments  # the open one may overlap the four kept
    again = on_dir_with(tmp_path, directory, "--checkpoint-after", "0")
    try:
        with again.client() as c:
            after = wait_status(c, lambda s: idle(s) and s.revision == before.revision)
    finally:
        again.terminate()
    assert after.circles == n0 + updates  # what the client sent, not what the daemon says it had
    assert world_and_goals(after) == world_and_goals(before)
    report = replay_file(first)
    assert report.equal, report.summary()
    assert any("were deleted" in n for n in report.notes), report.notes


def _chunks(path: Path) -> list[tuple[int, int, list[int]]]:
    """(offset, length, sequences) of every chunk, by mcap's own reader of the intact file."""
    out = []
    with open(path, "rb") as f:
        reader = make_reader(f)
        indexes = reader.get_summary().chunk_indexes
    data = path.read_bytes()
    for ci in indexes:
        body = data[ci.chunk_start_offset + 9: ci.chunk_start_offset + ci.chunk_length]
        from io import BytesIO

        chunk = Chunk.read(ReadDataStream(BytesIO(body)))
        out.append((ci.chunk_start_offset, ci.chunk_length,
                    [r.sequence for r in breakup_chunk(chunk) if isinstance(r, Message)]))
    return out


def _rx_in_chunk(path: Path, offset: int, length: int) -> set[int]:
    """Receive numbers of the inputs a chunk holds or marks applied (mcap's parser of one chunk)."""
    from io import BytesIO

    body = path.read_bytes()[offset + 9: offset + length]
    out = set()
    for r in breakup_chunk(Chunk.read(ReadDataStream(BytesIO(body)))):
        if isinstance(r, Message):
            data = json.loads(r.data)
            out.add(data["rx"] if "outcome" in data else r.sequence)
    return out - {0}


def _damage(data: bytes, offset: int, length: int, seed: int) -> bytes:
    """Random bytes over the middle of a chunk's compressed data."""
    rnd = random.Random(seed)
    out = bytearray(data)
    a = offset + length // 2
    out[a:a + 16] = bytes(rnd.randrange(256) for _ in range(16))
    return bytes(out)


@pytest.mark.parametrize("seed", range(3))
def test_a_bad_chunk_is_reported_and_the_chunks_after_it_are_read(tmp_path: Path, seed: int) -> None:
    path = tmp_path / "r.mcap"
    rec = Recorder(path, chunk_size=400)
    for i in range(300):
        rec.write("splinenav/m/inputs/pose", PoseUpdate(pose=(float(i), 1.0)), sequence=i + 1)
        if i % 5 == 4:
            rec.flush()
    rec.close()
    chunks = _chunks(path)
    k = len(chunks) // 3 + seed
    offset, length, lost = chunks[k]
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(_damage(path.read_bytes(), offset, length, seed))
    got = read_recording(bad)
    assert got.corrupt and not got.truncated
    assert [(d.offset, d.chunks, d.messages) for d in got.damage] == [(offset, 1, len(lost))]
    assert [m.sequence for m in got.messages] == [s for s in range(1, 301) if s not in lost]
    assert "CORRUPT" in got.damage_summary() and f"{len(lost)} message(s) lost" in got.damage_summary()
    # the same damage in a file cut by a crash (no footer): still corruption, and the rest up to the cut
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(bad.read_bytes()[: chunks[-3][0] + 5])
    got = read_recording(cut)
    assert got.truncated and len(got.damage) == 1 and got.damage[0].messages == len(lost)
    assert [m.sequence for m in got.messages] == [s for s in range(1, 301) if s not in lost][: len(got.messages)]
    assert got.messages[-1].sequence > max(lost)


def test_a_file_cut_anywhere_is_truncated_not_damaged(tmp_path: Path) -> None:
    """A crash cuts the file (it does not change bytes): at 300 random cuts the reader reports no damage and
    reads a prefix of the messages."""
    path = tmp_path / "r.mcap"
    with Recorder(path, chunk_size=300) as rec:
        for i in range(400):
            model = PoseUpdate(pose=(float(i), 1.0)) if i % 3 else AddCircle(op="add", id=f"c{i}", circle=(1, 2, 3))
            rec.write(f"splinenav/m/t{i % 7}", model, sequence=i + 1)  # channels and schemas mid-stream
            if i % 4 == 0:
                rec.flush()
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    for k in random.Random(5).sample(range(8, len(data)), 300):
        cut.write_bytes(data[:k])
        got = read_recording(cut)
        assert got.truncated and not got.corrupt, (k, got.damage)
        assert [m.sequence for m in got.messages] == list(range(1, len(got.messages) + 1))


def test_garbage_over_record_headers_is_passed_over(tmp_path: Path) -> None:
    """Damage that hits record framing (opcode and length): the reader finds the next chunk by its CRC."""
    path = tmp_path / "r.mcap"
    with Recorder(path, chunk_size=400) as rec:
        for i in range(200):
            rec.write("t", PoseUpdate(pose=(float(i), 1.0)), sequence=i + 1)
            if i % 5 == 4:
                rec.flush()
    chunks = _chunks(path)
    a = chunks[10][0] - 40  # the message indexes of chunk 9 and the header of chunk 10
    data = bytearray(path.read_bytes())
    data[a:a + 60] = b"\xff" * 60
    (tmp_path / "bad.mcap").write_bytes(bytes(data))
    got = read_recording(tmp_path / "bad.mcap")
    assert got.corrupt
    seqs = [m.sequence for m in got.messages]
    assert set(chunks[10][2]).isdisjoint(seqs) and set(chunks[11][2]) <= set(seqs) and seqs[-1] == 200


def _refused(capsys: pytest.CaptureFixture[str], path: Path, words: str) -> None:
    assert main(["replay", str(path)]) == 2
    err = capsys.readouterr().err
    assert words in err and str(path) in err, err


def test_replay_refuses_what_is_not_a_splinenav_recording(tmp_path: Path,
                                                         capsys: pytest.CaptureFixture[str]) -> None:
    noise = tmp_path / "noise.mcap"
    noise.write_bytes(random.Random(1).randbytes(20000))
    _refused(capsys, noise, "not an MCAP file")
    text = tmp_path / "notes.mcap"
    text.write_text("just some text\n" * 100, encoding="utf-8")
    _refused(capsys, text, "not an MCAP file")
    foreign = tmp_path / "foreign.mcap"
    with open(foreign, "wb") as f:
        w = Writer(f)
        w.start(profile="ros2", library="someone else")
        channel = w.register_channel("/odom", "json", w.register_schema("Odom", "jsonschema", b"{}"))
        for i in range(50):
            w.add_message(channel, i, json.dumps({"x": i}).encode(), i)
        w.finish()
    _refused(capsys, foreign, "not a splinenav recording")
    with pytest.raises(NotARecording):
        replay_file(foreign)


def _obstacle_run(tmp_path: Path, directory: Path, n: int, *extra: str) -> tuple:
    """A daemon on ``directory``: ``n`` independent additions, then SIGTERM; its state before the stop."""
    daemon = on_dir_with(tmp_path, directory, "--checkpoint-after", "0", *extra)
    try:
        with daemon.client() as c:
            for k in range(n):  # one at a time: each update's input and its AppliedInput in a chunk or two
                c.send_obstacles([AddCircle(op="add", id=f"rock-{k}", circle=(1.0 + 0.6 * k, 0.6, 0.2))])
                before = wait_status(c, lambda s, k=k: s.revision == k + 1 and idle(s))
    finally:
        assert daemon.terminate() == 0
    assert before.revision == n
    return daemon, before


def test_a_damaged_recording_restores_what_is_readable_and_says_it_is_corrupt(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    directory = tmp_path / "rec"
    n = 24
    _, before = _obstacle_run(tmp_path, directory, n)
    (path,) = sorted(directory.glob("*.mcap"))
    recording = read_recording(path)
    rx_of_update = {m.data["rx"] for m in recording.messages if m.schema == "AppliedInput"
                    and m.data["kind"] == "obstacles"}
    chunks = [c for c in _chunks(path) if _rx_in_chunk(path, c[0], c[1]) & rx_of_update]
    offset, length, _ = chunks[len(chunks) // 2]
    lost_updates = len(_rx_in_chunk(path, offset, length) & rx_of_update)
    path.write_bytes(_damage(path.read_bytes(), offset, length, 0))
    assert 0 < lost_updates < n // 2
    again = on_dir_with(tmp_path, directory, "--checkpoint-after", "0")
    try:
        with again.client() as c:
            status = wait_status(c, idle)
    finally:
        again.kill()
    line = next(x for x in again.output if "restored from" in x)
    assert "CORRUPT recording" in line and "1 chunk(s) unreadable" in line and "truncated" not in line, line
    assert f"{lost_updates} input(s) lost" in line, line
    # every update in an intact chunk, also after the damaged one, was re-run
    assert status.revision == n - lost_updates and status.circles == before.circles - lost_updates
    assert main(["replay", str(path)]) == 1
    assert "CORRUPT" in capsys.readouterr().out


@pytest.mark.parametrize("checkpoints", [False, True])
def test_a_restart_restores_across_the_rotated_segments(tmp_path: Path, checkpoints: bool) -> None:
    """Without checkpoints the whole run is re-run; with one after every input, the restart reads the run from
    the segment before the newest finished one that holds a checkpoint (and the first up to its world)."""
    directory = tmp_path / "rec"
    updates = 24 if checkpoints else 12
    daemon = on_dir_with(tmp_path, directory, "--checkpoint-after", "0.000001" if checkpoints else "0",
                         "--record-rotate-mb", "0.02")
    try:
        with daemon.client() as c:
            c.set_goal("a", (1.0, 5.0), (19.0, 5.5))
            for k in range(updates):
                c.send_obstacles([AddCircle(op="add", id=f"rock-{k}", circle=(0.6 + 0.6 * k, 0.6, 0.2))])
            c.send_pose("a", (1.5, 5.0))
            before = wait_status(c, lambda s: s.revision == updates and idle(s) and s.robots
                                 and s.robots[0].pose is not None and tuple(s.robots[0].pose) == (1.5, 5.0))
        time.sleep(0.7)  # the background flush: everything of the run is in the files
    finally:
        daemon.kill()
    (first,) = [p for p in directory.glob("*.mcap") if "." not in p.name[:-5]]
    segments = run_segments(first)
    assert len(segments) >= 3, segments
    again = on_dir_with(tmp_path, directory, "--checkpoint-after", "0")
    try:
        with again.client() as c:
            after = wait_status(c, lambda s: idle(s) and s.revision == before.revision)
    finally:
        again.terminate()
    assert world_and_goals(after) == world_and_goals(before)
    line = next(x for x in again.output if "restored from" in x)
    assert f"{len(segments)} segments" in line, line
    assert ("read from segment" in line) is checkpoints, line
    report = replay_file(first)
    assert report.equal and len(report.files) == len(segments), report.summary()


def test_poses_from_many_unknown_robots_open_no_channels(tmp_path: Path) -> None:
    from tests.service_support import DaemonProcess

    daemon = DaemonProcess(tmp_path).start()
    try:
        with daemon.client() as c:
            for k in range(300):
                c.send_pose(f"ghost-{k}", (1.0, 1.0))
            wait_status(c, lambda s: idle(s) and s.timings.queue_depth == 0)
            time.sleep(0.3)
    finally:
        daemon.terminate()
    recording = read_recording(daemon.recording)
    topics = {m.topic for m in recording.messages}
    assert sum(m.schema == "PoseUpdate" for m in recording.messages) == 300
    assert not [t for t in topics if "ghost" in t], sorted(topics)[:10]
    assert len(topics) < 12
