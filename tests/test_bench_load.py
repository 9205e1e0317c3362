"""``splinenav bench load`` end to end, small: a real daemon subprocess, two robots, three seconds of movers.

What must hold at any load is checked here: every robot is served, every published path is valid on the world
of the revision it names, and every goal and obstacle batch is accounted for (applied, or refused explicitly).
"""

from __future__ import annotations

from service.bench.load import LoadConfig, format_load, run_load


def test_two_robots_among_movers_are_served_safely() -> None:
    result = run_load(LoadConfig(robots=2, seconds=3.0))

    assert result["robots_with_path"] == 2
    safety = result["safety"]
    assert safety["invalid"] == 0, safety["examples"]
    in_force = safety["in_force"]  # every robot's path in force after every revision, by service.bench.oracle
    assert in_force["invalid"] == 0, in_force["examples"]
    assert in_force["revisions"] > 10 and in_force["checked"] >= in_force["revisions"], in_force
    assert safety["checked"] > 0 and safety["unchecked"] == 0
    batches = result["batches"]
    assert batches["sent"] > 10  # the movers' batch and ~5 per second
    assert batches["applied"] + batches["refused"] == batches["sent"], batches
    assert batches["applied_in_recording"] == batches["applied"]  # one revision per applied batch
    assert result["dropped"] == 0
    assert result["poses_per_s"] > 0 and result["updates_per_s"] > 0
    assert result["max_queue_depth"] is not None and result["max_queue_depth"] <= 256
    table = format_load([result])
    assert table.splitlines()[2].startswith("2 robots")


def test_an_overloaded_daemon_refuses_busy_and_its_queue_stays_within_the_limit() -> None:
    """Eight robots and 20 Hz poses and updates against queues of 3: BUSY refusals, bounded depth, nothing
    unaccounted for (every batch applied or refused, every refusal with its code)."""
    result = run_load(LoadConfig(robots=8, seconds=3.0, update_hz=20.0, pose_hz=20.0, queue_size=3,
                                 label="overload"))
    shed = result["shed"]
    assert sum(shed.values()) > 0 and result["daemon"]["busy"] == sum(shed.values()), (shed, result["daemon"])
    assert result["daemon"]["queue_depth_max"] <= 2 * 3  # two lanes (world updates, robots' inputs) of 3
    batches = result["batches"]
    assert batches["applied"] + batches["refused"] == batches["sent"], batches
    assert result["safety"]["invalid"] == 0 and result["safety"]["in_force"]["invalid"] == 0, result["safety"]
    # How many poses get coalesced depends on how fast the worker keeps up (a timing, not a property): the
    # coalescing itself is tested deterministically in test_service_wire (superseded poses and goals).
