"""The ``splinenav`` command: argument parsing only; the work lives in the service modules."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import get_args

from pydantic import BaseModel

from schemas import Scenario
from schemas.params import Method, Optimizer
from service.views.report import emit
from service.wire.zconfig import add_session_options, session_options

EXIT_OK, EXIT_NOT_OK, EXIT_INPUT = 0, 1, 2
"""0: the plan is OK; 1: another planning status; 2: unreadable or invalid input."""


def cmd_plan(args: argparse.Namespace) -> int:
    from schemas import PlanStatus
    from service.scenes import read_scenario, solve_with_events, with_overrides
    from service.views.report import summary

    scenario = read_scenario(args.scene)
    params = with_overrides(
        scenario.params, method=args.method, optimizer=args.optimizer, alpha=args.alpha, weights=args.weights,
        homotopies=args.homotopies,
    )
    world, outcome, replans = solve_with_events(scenario, params)
    result = outcome.to_result()
    result.replans = replans
    name = scenario.name or Path(args.scene).stem
    if args.plot:
        from service.views.plot import plot_outcome

        plot_outcome(world, outcome, args.plot, title=name,
                     start=scenario.start, goal=scenario.goal)
    emit(args, result.model_dump_json(indent=2), summary(result, name))
    return EXIT_OK if result.status == PlanStatus.OK else EXIT_NOT_OK


def cmd_scenes(args: argparse.Namespace) -> int:
    """Write the example scenes (service.bench.worlds.example_scenes) and the door-closing batch."""
    from service.bench.worlds import write_examples

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for path in write_examples(out):
        print(path)
    return EXIT_OK


def cmd_demo(args: argparse.Namespace) -> int:
    """The daemon on the bundled world, a simulated robot, obstacles that block its way; see service.cli.demo."""
    from service.cli.demo import run_demo

    return EXIT_OK if run_demo(Path(args.out_dir), port=args.port, figures=not args.no_figures) else EXIT_NOT_OK


def _load_scenario_input(path: str) -> Scenario:
    from service.scenes import read_scenario

    return read_scenario(path)


def _bundled_scenario() -> Scenario:
    from service.scenes import bundled

    return bundled("demo_world")


def cmd_serve(args: argparse.Namespace) -> int:
    from schemas import ServiceLimits
    from service.scenes import InputError
    from service.server.daemon import DaemonConfig, MapSpec, serve
    from service.views.rerun_log import parse_mode
    from service.wire.keys import check_segment

    specs = []
    for k, item in enumerate(args.map or ["demo"]):
        name, _, scene = item.partition("=")
        try:
            check_segment(name)
        except ValueError as exc:
            raise InputError(f"--map: {exc}") from exc
        scene = scene or (args.scenario if k == 0 else None)
        specs.append(MapSpec(name, _load_scenario_input(scene) if scene else _bundled_scenario()))
    try:
        parse_mode(args.rerun)
        limits = ServiceLimits(max_payload_bytes=args.max_payload_bytes, max_ops_per_update=args.max_ops,
                               queue_size=args.queue_size, max_circles=args.max_circles,
                               max_robots=args.max_robots, max_robot_radii=args.max_robot_radii,
                               max_time_budget_s=args.max_time_budget, max_homotopies=args.max_homotopies,
                               max_knots=args.max_knots, max_nm_iterations=args.max_nm_iterations,
                               reconsider_period_s=args.reconsider_period)
    except ValueError as exc:
        raise InputError(str(exc)) from exc
    if not 1 <= args.plan_threads <= 16:
        raise InputError(f"--plan-threads must be between 1 and 16, got {args.plan_threads}")
    if not args.checkpoint_after >= 0:
        raise InputError(f"--checkpoint-after must be >= 0 (0: never), got {args.checkpoint_after:g}")
    for name in ("record_rotate_mb", "record_rotate_s"):
        if not getattr(args, name) >= 0:
            raise InputError(f"--{name.replace('_', '-')} must be >= 0 (0: never), got {getattr(args, name):g}")
    from service.recording.recorder import MIN_KEEP

    if args.record_keep and args.record_keep < MIN_KEEP:
        raise InputError(f"--record-keep must be 0 (keep every segment) or at least {MIN_KEEP}, got {args.record_keep}")
    if args.record_keep and not args.checkpoint_after:
        raise InputError("--record-keep needs checkpoints (--checkpoint-after > 0): a restart starts from one")
    if args.record_keep and not (args.record_rotate_mb or args.record_rotate_s):
        raise InputError("--record-keep needs rotation (--record-rotate-mb or --record-rotate-s)")
    if not (args.liveliness_grace >= 0 and args.liveliness_grace < float("inf")):
        raise InputError(f"--liveliness-grace must be a finite number of seconds >= 0, got {args.liveliness_grace:g}")
    record = None if args.record in ("off", "none") else Path(args.record)
    session = session_options(args, serve=True)
    config = DaemonConfig(maps=specs, listen=session["listen"], connect=session["connect"],
                          zenoh_config=session["config_file"], mode=session["mode"], scouting=session["scouting"],
                          record=record,
                          rerun=args.rerun, limits=limits, restore=not args.fresh,
                          checkpoint_after_s=args.checkpoint_after,
                          rotate_bytes=int(args.record_rotate_mb * 1e6) if args.record_rotate_mb else None,
                          rotate_s=args.record_rotate_s or None, keep_segments=args.record_keep or None,
                          foxglove=not args.no_foxglove,
                          liveliness_grace_s=args.liveliness_grace, ros2=args.ros2 or args.ros2_prefix is not None,
                          ros2_prefix=args.ros2_prefix or "", plan_threads=args.plan_threads,
                          argv=["splinenav", *sys.argv[1:]])
    code = serve(config, announce=lambda line: print(line, flush=True))
    _exit_now(code)
    return code  # not reached


def _exit_now(code: int) -> None:
    """End the process without the interpreter's finalisation, once the daemon has closed what it owns (session,
    workers, views, the recording: ``Daemon.close``). Native threads that outlive it (zenoh's runtime, numba's and
    BLAS's pools) can wake during finalisation and abort the process (SIGABRT, seen about once in four test-suite
    runs on a stop by SIGTERM); a stopped daemon has nothing left for finalisation to do."""
    import logging
    import os

    logging.shutdown()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


def _client(args: argparse.Namespace):  # noqa: ANN202 - service.client.Client
    from service.client import Client

    session = session_options(args, serve=False)
    return Client(args.map, session["connect"], config_file=session["config_file"], timeout=args.timeout,
                  mode=session["mode"])


def _point(text: str, flag: str) -> tuple[float, float]:
    from service.scenes import InputError

    try:
        x, y = (float(v) for v in text.split(","))
    except ValueError as exc:
        raise InputError(f"{flag}: expected X,Y, got {text!r}") from exc
    return x, y


def cmd_query(args: argparse.Namespace) -> int:
    from pydantic import ValidationError

    from schemas import PlanRequest, PlanStatus
    from schemas.common import describe_validation
    from service.client import ClientError
    from service.scenes import InputError, with_overrides

    params = with_overrides(_default_params(), method=args.method, alpha=args.alpha, weights=args.weights)
    if args.homotopies is not None:
        params = params.model_copy(update={"homotopies": args.homotopies})
    try:
        request = PlanRequest(start=_point(args.start, "--start"), goal=_point(args.goal, "--goal"),
                              robot_radius=args.radius, params=params)
    except ValidationError as exc:
        raise InputError(f"invalid plan request:\n{describe_validation(exc)}") from exc
    try:
        with _client(args) as client:
            reply = client.plan_request(request)
    except ClientError as exc:
        raise InputError(str(exc)) from exc
    length = f", length {reply.length:.6g}" if reply.length is not None else ""
    cost = f", cost {reply.cost.total:.6g}" if reply.cost is not None else ""
    emit(args, reply.model_dump_json(indent=2),
          f"{reply.status}: {reply.message}\n  {len(reply.path)} path points{length}{cost}, "
          f"{len(reply.candidates)} class(es), revision {reply.revision}, {reply.time_ms:.1f} ms on map {reply.map}")
    return EXIT_OK if reply.status == PlanStatus.OK else EXIT_NOT_OK


def _default_params():  # noqa: ANN202
    from schemas import PlannerParams

    return PlannerParams()


def cmd_send_obstacles(args: argparse.Namespace) -> int:
    from pydantic import ValidationError

    from schemas import ObstacleUpdate
    from schemas.common import describe_validation
    from service.client import ClientError
    from service.scenes import InputError

    try:
        raw = json.loads(Path(args.file).read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise InputError(f"{args.file}: {exc}") from exc
    if isinstance(raw, list):
        raw = {"seq": 0, "ops": raw}
    try:
        update = ObstacleUpdate.model_validate(raw)
    except ValidationError as exc:
        raise InputError(f"{args.file}: invalid obstacle update:\n{describe_validation(exc)}") from exc
    try:
        with _client(args) as client:
            errors = client.follow_errors()
            client.send_obstacles(update)
            refused = _await_refusal(errors, update.seq, args.wait)
    except ClientError as exc:
        raise InputError(str(exc)) from exc
    if refused is not None:
        emit(args, refused.model_dump_json(indent=2), f"refused: {refused.code}: {refused.message}" +
              "".join(f"\n  {d}" for d in refused.details))
        return EXIT_NOT_OK
    emit(args, {"sent": len(update.ops), "seq": update.seq, "key": f"splinenav/{args.map}/obstacles"},
          f"sent {len(update.ops)} op(s), seq {update.seq}, to splinenav/{args.map}/obstacles")
    return EXIT_OK


def _await_refusal(errors, seq: int, wait: float):  # noqa: ANN001, ANN202 - Follower, ErrorMessage | None
    """The daemon's refusal of our batch, if one comes within ``wait`` seconds (it refuses fast or not at all)."""
    import queue

    try:
        return errors.wait_for(lambda e: e.key.endswith("/obstacles") and e.seq == seq, timeout=wait)
    except queue.Empty:
        return None


def cmd_status(args: argparse.Namespace) -> int:
    from service.client import ClientError
    from service.scenes import InputError

    try:
        with _client(args) as client:
            live = client.live(timeout=min(args.timeout, 2.0))
            status = client.status()
    except ClientError as exc:
        raise InputError(str(exc)) from exc
    data = {**status.model_dump(mode="json"), "live": live}
    t = status.timings
    lines = [f"map {status.map}: revision {status.revision}, {status.circles} circles, {len(status.robots)} robot(s) "
             f"with a goal, up {status.uptime_s:.0f} s ({status.engine} world)",
             f"  live daemons: {', '.join(live['daemons']) or 'none'}",
             f"  live robots (liveliness tokens): {', '.join(live['robots']) or 'none'}",
             *(f"  robot {r.robot_id}: {r.status}, {r.path_points} path points, revision {r.revision}"
               for r in status.robots),
             f"  plans {t.plans}, updates {t.updates}, path updates {t.path_updates}, errors {t.errors}, "
             f"busy {t.busy}, queue {t.queue_depth}"]
    emit(args, json.dumps(data, indent=2), "\n".join(lines))
    return EXIT_OK


def cmd_replay(args: argparse.Namespace) -> int:
    from service.recording.recorder import NotARecording
    from service.replay import replay_file
    from service.scenes import InputError

    if not Path(args.file).is_file():
        raise InputError(f"{args.file}: no such file")
    if args.foxglove and Path(args.foxglove).resolve() == Path(args.file).resolve():
        raise InputError("--foxglove: write the converted copy to another file than the recording")
    try:
        report = replay_file(Path(args.file), rrd=Path(args.rrd) if args.rrd else None, check=not args.no_check,
                             foxglove=Path(args.foxglove) if args.foxglove else None, progress=True)
    except NotARecording as exc:
        raise InputError(str(exc)) from exc
    emit(args, report.as_json(), report.summary())
    return EXIT_OK if report.equal else EXIT_NOT_OK


def cmd_schemas(args: argparse.Namespace) -> int:
    """JSON Schema of every exported pydantic model, for clients in other languages."""
    import schemas

    out_dir = Path(args.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    for name in schemas.__all__:
        model = getattr(schemas, name)
        if isinstance(model, type) and issubclass(model, BaseModel):
            (out_dir / f"{name}.json").write_text(json.dumps(model.model_json_schema(), indent=2) + "\n")
            print(out_dir / f"{name}.json")
    return EXIT_OK


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("splinenav")
    except PackageNotFoundError:  # run from a source tree that was never installed
        return "unknown"


METHODS = get_args(Method)
OPTIMIZERS = get_args(Optimizer)


def build_parser(bench: bool = True) -> argparse.ArgumentParser:
    """The whole command line; ``bench=False`` leaves out the benchmarks' sub-commands (a faster start)."""
    parser = argparse.ArgumentParser(prog="splinenav", description="Spline path planning among circular obstacles.")
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser("plan", help="plan one scenario file")
    p.add_argument("scene", help="scenario JSON file; its params are the defaults")
    p.add_argument("--method", choices=METHODS, help="initial spline: smart (Voronoi) or original (straight line)")
    p.add_argument("--optimizer", choices=OPTIMIZERS, help="via-point optimisation")
    p.add_argument("--alpha", metavar="DIST", help="desired obstacle distance for the safety term, or 'none'")
    p.add_argument("--weights", metavar="G1,G2,G3,G4", help="cost weights of T, R, L, A")
    p.add_argument("--homotopies", type=int, metavar="K", help="homotopy classes to optimise (default 3)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--out", metavar="FILE", help="write the result JSON to FILE")
    p.add_argument("--plot", metavar="FIG.png", help="draw the plan")
    p.set_defaults(func=cmd_plan)

    b = sub.add_parser("bench", help="benchmarks: methods, peers, dynamic, service, load, hostile, ...",
                       description="One sub-command per benchmark; `splinenav bench NAME --help` for its options.")
    if bench:  # the benchmarks' own parsers, imported only for them (they pull in zenoh, OMPL, the planner)
        from service.bench import add_parsers
        from service.views.report import add_output_options

        common = argparse.ArgumentParser(add_help=False)
        add_output_options(common, "the rows")
        add_parsers(b.add_subparsers(dest="benchmark", metavar="BENCHMARK", required=True), common)

    sc = sub.add_parser("scenes", help="write the example scenes (buildings, corridors, a spiral, rooms with doors)")
    sc.add_argument("--out", default="scenes", metavar="DIR", help="output directory (default: scenes)")
    sc.set_defaults(func=cmd_scenes)

    d = sub.add_parser("demo", help="the daemon, a simulated robot and obstacles that block its way")
    d.add_argument("--out-dir", default="recordings", help="where the recording, .rrd and figures go")
    d.add_argument("--port", type=int, default=0, help="loopback port of the daemon (default: a free one)")
    d.add_argument("--no-figures", action="store_true", help="skip the two method figures")
    d.set_defaults(func=cmd_demo)

    sv = sub.add_parser("serve", help="run the replanning daemon (zenoh)")
    sv.add_argument("--map", action="append", metavar="NAME[=SCENARIO]",
                    help="a map to serve (repeatable; default: demo on the bundled world)")
    sv.add_argument("--scenario", metavar="FILE", help="initial world of the first map (its circles and bounds)")
    add_session_options(sv, serve=True)
    sv.add_argument("--record", default="recordings", metavar="DIR|FILE.mcap|off",
                    help="MCAP recording: a directory (one file per run), a file, or off (default: recordings)")
    sv.add_argument("--record-rotate-mb", type=float, default=64.0, metavar="MB",
                    help="start a new segment of the recording (<run>.0001.mcap, ...) after MB megabytes (64; "
                         "0: never); a restart reads a run's segments in order")
    sv.add_argument("--record-rotate-s", type=float, default=0.0, metavar="S",
                    help="... or after S seconds (0: never)")
    sv.add_argument("--record-keep", type=int, default=0, metavar="N",
                    help="keep the run's first segment and its newest segments, N in all, deleting older ones at "
                         "a rotation once a later segment holds every map's checkpoint (0: keep all; at least 3); "
                         "a replay of such a run starts from its first checkpoint after the gap")
    sv.add_argument("--rerun", default="off", metavar="MODE", help="spawn | save:FILE.rrd | connect:ADDR | off")
    sv.add_argument("--max-payload-bytes", type=int, default=1_000_000, help="payload size limit (1000000)")
    sv.add_argument("--max-ops", type=int, default=1000, help="ops per obstacle update (1000)")
    sv.add_argument("--queue-size", type=int, default=256,
                    help="pending world updates, and pending robot inputs, per map before BUSY (256 each)")
    sv.add_argument("--checkpoint-after", type=float, default=2.0, metavar="S",
                    help="record the whole map state after every S seconds of worker time on inputs that change "
                         "it, so that a restart re-runs about S seconds of work (2; 0: never, a restart re-runs "
                         "the whole history)")
    sv.add_argument("--reconsider-period", type=float, default=2.0, metavar="S",
                    help="after obstacle moves, re-plan a robot's valid path for a cheaper class at most every S "
                         "seconds (2); blocked paths are switched and refined at once")
    sv.add_argument("--plan-threads", type=int, default=1, metavar="N",
                    help="plan queries and goals' first paths computing at once, beside the world lane (1); the "
                         "turns go to the jobs that have had the least time, so a cheap query is answered while "
                         "expensive ones run (more than 1 overlaps only where the kernels release the GIL)")
    sv.add_argument("--fresh", action="store_true",
                    help="with --record DIR: start from the scenario, not from the history in DIR's newest "
                         "recording (by default a restart continues where the last run stopped or crashed)")
    sv.add_argument("--max-circles", type=int, default=20_000, help="circles a map may hold (20000)")
    sv.add_argument("--max-robots", type=int, default=256, help="robots with a goal per map (256)")
    sv.add_argument("--max-robot-radii", type=int, default=4,
                    help="distinct robot radii per map, each a graph kept up to date (4)")
    sv.add_argument("--max-time-budget", type=float, default=30.0, help="cap on a request's time_budget_s (30)")
    serve_work_limits(sv)
    sv.add_argument("--liveliness-grace", type=float, default=5.0, metavar="S",
                    help="drop a robot S seconds after its liveliness token (Client.declare_robot) disappeared, "
                         "unless it came back (5); robots without a token are never dropped")
    sv.add_argument("--no-foxglove", action="store_true",
                    help="leave Foxglove's view channels (SceneUpdate, PosesInFrame, cost) out of the recording")
    sv.add_argument("--ros2", action="store_true",
                    help="serve ROS 2 robots through zenoh-bridge-ros2dds: PoseStamped on <map>/<robot>/goal_pose and "
                         "<map>/<robot>/pose, nav_msgs/Path on <map>/<robot>/plan (CDR); see docs/ecosystem.md")
    sv.add_argument("--ros2-prefix", metavar="PREFIX",
                    help="with --ros2: keys PREFIX/<map>/<robot>/... (implies --ros2)")
    sv.set_defaults(func=cmd_serve)

    def output_options(p: argparse.ArgumentParser) -> None:
        p.add_argument("--json", action="store_true", help="print the result as JSON (default: a summary)")
        p.add_argument("--out", metavar="FILE", help="write the result JSON to FILE")

    def client_options(p: argparse.ArgumentParser) -> None:
        p.add_argument("--map", default="demo", help="map name (default: demo)")
        add_session_options(p, serve=False)
        p.add_argument("--timeout", type=float, default=30.0, help="seconds to wait for the daemon (30)")
        output_options(p)

    q = sub.add_parser("query", help="ask the daemon for a plan; --json prints the reply JSON")
    client_options(q)
    q.add_argument("--start", required=True, metavar="X,Y")
    q.add_argument("--goal", required=True, metavar="X,Y")
    q.add_argument("--radius", type=float, help="robot radius (default: the map's)")
    q.add_argument("--method", choices=METHODS)
    q.add_argument("--alpha", metavar="DIST")
    q.add_argument("--weights", metavar="G1,G2,G3,G4")
    q.add_argument("--homotopies", type=int, metavar="K", help="number of homotopy classes")
    q.set_defaults(func=cmd_query)

    so = sub.add_parser("send-obstacles", help="send an obstacle update batch (JSON file) to the daemon")
    client_options(so)
    so.add_argument("file", metavar="FILE.json", help='{"seq": N, "ops": [...]} or a plain list of ops')
    so.add_argument("--wait", type=float, default=1.0, help="seconds to wait for a refusal (1)")
    so.set_defaults(func=cmd_send_obstacles)

    st = sub.add_parser("status", help="the daemon's status of a map, and the daemons and robots alive on it")
    client_options(st)
    st.set_defaults(func=cmd_status)

    rp = sub.add_parser("replay", help="replay a recording into a fresh planner and compare; or convert to rerun")
    rp.add_argument("file", metavar="FILE.mcap")
    rp.add_argument("--rrd", metavar="OUT.rrd", help="also write a rerun recording")
    rp.add_argument("--no-check", action="store_true", help="only convert (with --rrd); do not compare")
    rp.add_argument("--foxglove", metavar="OUT.mcap",
                    help="write a copy of the recording with Foxglove's view channels added (for older files)")
    output_options(rp)
    rp.set_defaults(func=cmd_replay)

    s = sub.add_parser("schemas", help="write the JSON Schema of every message model")
    s.add_argument("--out", required=True, metavar="DIR", help="output directory")
    s.set_defaults(func=cmd_schemas)
    return parser


def serve_work_limits(sv: argparse.ArgumentParser) -> None:
    """``serve`` caps on the request parameters that multiply a plan's work (``ServiceLimits``)."""
    sv.add_argument("--max-homotopies", type=int, default=8, help="cap on a request's homotopies (8)")
    sv.add_argument("--max-knots", type=int, default=32, help="cap on a request's max_knots (32)")
    sv.add_argument("--max-nm-iterations", type=int, default=5000, help="cap on a request's max_nm_iterations (5000)")


def main(argv: Sequence[str] | None = None) -> int:
    from service.scenes import InputError

    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(bench=argv[:1] == ["bench"])
    args = parser.parse_args(argv)
    if args.command is None:  # a bare `splinenav`: what it can do, not an error
        parser.print_help()
        return EXIT_OK
    try:
        return args.func(args)
    except InputError as exc:
        print(f"splinenav {args.command}: {exc}", file=sys.stderr)
        return EXIT_INPUT


if __name__ == "__main__":
    sys.exit(main())
