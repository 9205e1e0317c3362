"""Generated indoor-like worlds: buildings, corridors and spirals whose walls are lines of touching circles.

Indoor maps are rooms and corridors whose walls touch: one compound obstacle bounds a room (or a corridor) on
every side, which is what the Voronoi graph's pruning must get right (docs/planner-completeness.md). These
pure functions return scenario dicts in the format of the scenario files (``schemas.Scenario``), seeded, at
any scale: every length is a multiple of ``scale`` (the robot radius is ``0.4 * scale``, a wall circle's
radius ``0.5 * scale``), so the same seed gives the same world at 0.01 and at 1000.

They feed the property test (tests/test_completeness.py), the ``generated`` benchmark family
(``splinenav bench peers --generated N``) and the example scenes in ``scenes/``. No expectation is set: the right
outcome is the reference's to say (``planner_core.optima`` or a grid search).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from planner_core.world.obstacles import World
from schemas import Scenario

ROBOT = 0.4  # robot radius, in units of the scale
WALL_R = 0.5  # radius of a wall circle
WALL_STEP = 0.5  # spacing of the wall circles' centres (they overlap: one compound obstacle)
FAMILIES = ("building", "serpentine", "l_corridor", "spiral", "mixed", "room_two_doors")
"""The example scenes in the repository's ``scenes/`` folder are ``example_scenes()``; ``splinenav scenes``
rewrites them."""


def wall_line(a: Sequence[float], b: Sequence[float], r: float = WALL_R, step: float = WALL_STEP) -> np.ndarray:
    """Circles of radius ``r`` with centres from ``a`` to ``b`` (both included) at most ``step`` apart."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    n = max(1, int(np.ceil(np.hypot(*(b - a)) / step)))
    t = np.linspace(0.0, 1.0, n + 1)
    return np.column_stack((a + t[:, None] * (b - a), np.full(n + 1, r)))


def wall_with_doors(a: Sequence[float], b: Sequence[float], doors: Sequence[tuple[float, float]],
                    r: float = WALL_R, step: float = WALL_STEP) -> np.ndarray:
    """A wall from ``a`` to ``b`` with openings: ``doors`` are (position of the door's middle along the wall,
    clear width between the circles' surfaces), in the wall's length units."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    length = float(np.hypot(*(b - a)))
    u = (b - a) / length
    pieces, at = [], 0.0
    for mid, width in sorted(doors):
        lo, hi = mid - 0.5 * width - r, mid + 0.5 * width + r  # centres of the circles at the door's sides
        if lo > at:
            pieces.append(wall_line(a + at * u, a + lo * u, r, step))
        at = max(at, hi)
    if at <= length:
        pieces.append(wall_line(a + at * u, b, r, step))
    return np.concatenate(pieces) if pieces else np.zeros((0, 3))


def _dedupe(circles: np.ndarray, scale: float) -> np.ndarray:
    """Drop circles whose centre repeats one before it (walls meeting at a corner share their end circle)."""
    key = np.round(circles / (1e-6 * scale)).astype(np.int64)
    _, first = np.unique(key, axis=0, return_index=True)
    return circles[np.sort(first)]


def _scene(name: str, description: str, bounds: Sequence[float], circles: np.ndarray, start: Sequence[float],
           goal: Sequence[float], scale: float) -> dict:
    """A scenario dict with every length multiplied by ``scale``."""
    circles = _dedupe(np.asarray(circles, float).reshape(-1, 3), 1.0)
    return {
        "name": name,
        "description": description,
        "bounds": [float(v) * scale for v in bounds],
        "robot_radius": ROBOT * scale,
        "circles": [[float(x) * scale, float(y) * scale, float(r) * scale] for x, y, r in circles],
        "start": [float(v) * scale for v in start],
        "goal": [float(v) * scale for v in goal],
    }


def _door_width(rng: np.random.Generator) -> float:
    """Mostly wide doors, some near the robot's diameter (0.8), some too narrow for it."""
    kind = rng.random()
    if kind < 0.7:
        return float(rng.uniform(1.6, 3.5))
    if kind < 0.85:
        return float(rng.uniform(0.7, 1.1))
    return float(rng.uniform(0.2, 0.6))


def _free_point(rng: np.random.Generator, circles: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                clearance: float, tries: int = 200) -> np.ndarray | None:
    """A uniform point in the box [lo, hi] at least ``clearance`` from every circle (None if none found)."""
    for _ in range(tries):
        p = rng.uniform(lo, hi)
        if len(circles) == 0 or (np.hypot(*(circles[:, :2] - p).T) - circles[:, 2]).min() >= clearance:
            return p
    return None


def building(seed: int, scale: float = 1.0, rows: int | None = None, cols: int | None = None,
             forest: int = 0, size: float | None = None) -> dict:
    """Rooms on a grid, walls of touching circles, random doors (some too narrow), some rooms closed;
    start and goal in random rooms or outside. ``forest`` random circles are scattered around it. The
    scene's extra field ``doors`` lists every door as ``[x, y, clear width]`` (its middle)."""
    rng = np.random.default_rng(seed)
    rows = int(rng.integers(2, 4)) if rows is None else rows
    cols = int(rng.integers(2, 4)) if cols is None else cols
    drawn = float(rng.uniform(5.0, 8.0))  # drawn either way: a given size keeps the rest of the seed's world
    size = drawn if size is None else float(size)
    margin = 4.0
    x0 = y0 = margin
    xs = x0 + size * np.arange(cols + 1)
    ys = y0 + size * np.arange(rows + 1)
    closed = {(i, j) for i in range(cols) for j in range(rows) if rng.random() < 0.15}

    def doors_of(length: float, between: tuple[tuple[int, int], ...]) -> list[tuple[float, float]]:
        if any(c in closed for c in between):
            return []
        count = 1 if rng.random() < 0.6 else (0 if rng.random() < 0.5 else 2)
        out = []
        for k in range(count):
            width = _door_width(rng)
            lo, hi = 1.0 + 0.5 * width, length - 1.0 - 0.5 * width
            if hi > lo:
                part = (hi - lo) / count
                out.append((float(rng.uniform(lo + k * part, lo + (k + 1) * part)), width))
        return out

    walls, door_list = [], []
    for j, y in enumerate(ys):  # horizontal walls: between rooms (i, j-1) and (i, j)
        for i in range(cols):
            rooms = tuple(c for c in ((i, j - 1), (i, j)) if 0 <= c[1] < rows)
            doors = doors_of(size, rooms) if len(rooms) == 2 or rng.random() < 0.3 else []
            walls.append(wall_with_doors((xs[i], y), (xs[i + 1], y), doors))
            door_list += [(xs[i] + mid, y, width) for mid, width in doors]
    for i, x in enumerate(xs):  # vertical walls
        for j in range(rows):
            rooms = tuple(c for c in ((i - 1, j), (i, j)) if 0 <= c[0] < cols)
            doors = doors_of(size, rooms) if len(rooms) == 2 or rng.random() < 0.3 else []
            walls.append(wall_with_doors((x, ys[j]), (x, ys[j + 1]), doors))
            door_list += [(x, ys[j] + mid, width) for mid, width in doors]
    circles = np.concatenate(walls)
    width, height = xs[-1] + margin, ys[-1] + margin
    if forest:
        extra = []
        for _ in range(forest * 10):
            if len(extra) >= forest:
                break
            p = rng.uniform((0.5, 0.5), (width - 0.5, height - 0.5))
            inside = (x0 - 1.5 < p[0] < xs[-1] + 1.5) and (y0 - 1.5 < p[1] < ys[-1] + 1.5)
            if not inside:
                extra.append((*p, float(rng.uniform(0.3, 1.0))))
        if extra:
            circles = np.concatenate([circles, np.array(extra)])

    def endpoint() -> np.ndarray:
        clear = 2.0 * ROBOT
        if rng.random() < 0.25:  # outside the building
            p = _free_point(rng, circles, np.array([0.6, 0.6]), np.array([width - 0.6, height - 0.6]), clear)
        else:
            i, j = int(rng.integers(cols)), int(rng.integers(rows))
            lo = np.array([xs[i], ys[j]]) + 1.2
            p = _free_point(rng, circles, lo, lo + size - 2.4, clear)
        return p if p is not None else np.array([0.6, 0.6])

    start, goal = endpoint(), endpoint()
    name = "mixed" if forest else "building"
    scene = _scene(f"{name}_{seed}", f"{rows}x{cols} rooms of {size:.1f} with walls of touching circles, random "
                   f"doors, {len(closed)} closed room(s){f', {forest} trees' if forest else ''} (seed {seed})",
                   (0.0, 0.0, width, height), circles, start, goal, scale)
    scene["doors"] = [[float(v) * scale for v in door] for door in door_list]
    return scene


def serpentine(seed: int, scale: float = 1.0, turns: int | None = None) -> dict:
    """A closed box cut by parallel walls with the gap alternately at the top and the bottom: one winding
    corridor from the first lane to the last, all bounded by one compound obstacle."""
    rng = np.random.default_rng(seed)
    turns = int(rng.integers(3, 8)) if turns is None else turns
    lane = float(rng.uniform(1.8, 3.5))  # clear width of a lane
    gap = float(rng.uniform(1.5, 3.0)) if rng.random() < 0.85 else float(rng.uniform(0.4, 1.0))
    height = float(rng.uniform(8.0, 14.0))
    pitch = lane + 2 * WALL_R
    x0, y0 = 1.0, 1.0
    width = pitch * (turns + 1)
    box = [wall_line((x0, y0), (x0 + width, y0)), wall_line((x0 + width, y0), (x0 + width, y0 + height)),
           wall_line((x0 + width, y0 + height), (x0, y0 + height)), wall_line((x0, y0 + height), (x0, y0))]
    inner = []
    for k in range(1, turns + 1):
        x = x0 + k * pitch
        if k % 2:  # gap at the top
            inner.append(wall_line((x, y0), (x, y0 + height - WALL_R - gap - WALL_R)))
        else:
            inner.append(wall_line((x, y0 + height), (x, y0 + WALL_R + gap + WALL_R)))
    circles = np.concatenate(box + inner)
    start = (x0 + 0.5 * pitch, y0 + 1.5 + rng.uniform(0, 1))
    last = x0 + (turns + 0.5) * pitch
    goal = (last, y0 + (height - 1.5 - rng.uniform(0, 1) if turns % 2 else 1.5 + rng.uniform(0, 1)))
    return _scene(f"serpentine_{seed}", f"serpentine corridor, {turns} turns, lanes {lane:.2f} wide, gaps "
                  f"{gap:.2f} (seed {seed})", (0.0, 0.0, x0 + width + 1.0, y0 + height + 1.0), circles, start, goal,
                  scale)


def l_corridor(seed: int, scale: float = 1.0) -> dict:
    """An L-shaped corridor closed at both ends, start at one end, goal at the other."""
    rng = np.random.default_rng(seed)
    w = float(rng.uniform(1.0, 3.0))
    pinch = float(rng.uniform(0.2, 1.2)) if rng.random() < 0.25 else None  # a narrowing half way
    a, b = float(rng.uniform(8.0, 20.0)), float(rng.uniform(8.0, 20.0))
    t = w + 2 * WALL_R  # centre line to centre line across the corridor
    o = 2.0
    # Outer wall: along the bottom then up the right; inner wall offset by t inwards.
    outer = [wall_line((o, o), (o + a, o)), wall_line((o + a, o), (o + a, o + b))]
    inner = [wall_line((o, o + t), (o + a - t, o + t)), wall_line((o + a - t, o + t), (o + a - t, o + b))]
    caps = [wall_line((o, o), (o, o + t)), wall_line((o + a - t, o + b), (o + a, o + b))]
    circles = np.concatenate(outer + inner + caps)
    if pinch is not None and t - WALL_R - pinch > 0.05:  # a circle on the outer wall leaves ``pinch`` open
        circles = np.concatenate([circles, [[o + 0.5 * a, o, t - WALL_R - pinch]]])
    start = (o + WALL_R + ROBOT * 2 + 0.2, o + 0.5 * t)
    goal = (o + a - 0.5 * t, o + b - WALL_R - ROBOT * 2 - 0.2)
    narrow = f", narrowed to {pinch:.2f}" if pinch is not None else ""
    return _scene(f"l_corridor_{seed}", f"closed L-shaped corridor {w:.2f} wide{narrow}, arms {a:.1f} and {b:.1f} "
                  f"(seed {seed})", (0.0, 0.0, o + a + 2.0, o + b + 2.0), circles, start, goal, scale)


def spiral(seed: int, scale: float = 1.0) -> dict:
    """A spiral wall of touching circles; the start at its centre, the goal outside."""
    rng = np.random.default_rng(seed)
    w = float(rng.uniform(1.2, 3.0)) if rng.random() < 0.85 else float(rng.uniform(0.4, 0.8))
    turns = float(rng.uniform(1.5, 3.5))
    pitch = w + 2 * WALL_R  # radial distance between successive arms (centre to centre)
    r0 = float(rng.uniform(1.5, 3.0))
    theta = [0.0]
    end = 2 * np.pi * turns
    while theta[-1] < end:  # arc-length steps of WALL_STEP along r = r0 + pitch * theta / (2 pi)
        r = r0 + pitch * theta[-1] / (2 * np.pi)
        theta.append(theta[-1] + WALL_STEP / np.hypot(r, pitch / (2 * np.pi)))
    th = np.array(theta)
    rad = r0 + pitch * th / (2 * np.pi)
    extent = rad[-1] + 4.0
    c = np.array([extent, extent])
    phase = float(rng.uniform(0, 2 * np.pi))
    pts = c + rad[:, None] * np.column_stack((np.cos(th + phase), np.sin(th + phase)))
    circles = np.column_stack((pts, np.full(len(pts), WALL_R)))
    goal_angle = float(rng.uniform(0, 2 * np.pi))
    goal = c + (extent - 1.5) * np.array([np.cos(goal_angle), np.sin(goal_angle)])
    return _scene(f"spiral_{seed}", f"spiral wall, {turns:.1f} turns, corridor {w:.2f} wide, start at the centre "
                  f"(seed {seed})", (0.0, 0.0, 2 * extent, 2 * extent), circles, c, goal, scale)


def room_two_doors(seed: int = 0, scale: float = 1.0) -> dict:
    """One square room with a door in its top wall and one in its bottom wall, the start inside, the goal
    outside to the right: two ways out, two homotopy classes (and the walls are two compound obstacles)."""
    rng = np.random.default_rng(seed)
    size = 10.0
    o = 5.0
    top = float(rng.uniform(6.0, 8.0))
    bottom = float(rng.uniform(2.5, 4.0))
    walls = [wall_with_doors((o, o), (o + size, o), [(bottom, 2.5)]),
             wall_with_doors((o, o + size), (o + size, o + size), [(top, 2.5)]),
             wall_line((o, o), (o, o + size)), wall_line((o + size, o), (o + size, o + size))]
    circles = np.concatenate(walls)
    start = (o + 0.3 * size, o + 0.5 * size)
    goal = (o + size + 3.5, o + 0.5 * size)
    scene = _scene(f"room_two_doors_{seed}", "a room with a door at the top and one at the bottom; start inside, "
                   "goal outside to the right; the events close the top door (the way in use), then the bottom one, "
                   "then open the top one again", (0.0, 0.0, 2 * o + size, 2 * o + size), circles, start, goal, scale)
    gates = {"bottom": (o + bottom, o, 1.9), "top": (o + top, o + size, 1.9)}  # circles that close the doors
    scene["events"] = [
        {"op": "add", "id": "gate_top", "circle": [v * scale for v in gates["top"]]},
        {"op": "add", "id": "gate_bottom", "circle": [v * scale for v in gates["bottom"]]},
        {"op": "remove", "id": "gate_top"},
    ]
    return scene


def issue_room(scale: float = 1.0) -> dict:
    """Issue 10's first example: a square room of circles (r 0.5, spaced 0.5: one compound obstacle), a door
    3.5 wide, an inner wall attached to the top wall; start inside, goal outside."""
    o, size = 3.0, 12.0
    circles = np.concatenate([
        wall_with_doors((o, o), (o + size, o), [(6.0, 3.5)]), wall_line((o, o + size), (o + size, o + size)),
        wall_line((o, o), (o, o + size)), wall_line((o + size, o), (o + size, o + size)),
        wall_line((o + 6.0, o + size), (o + 6.0, o + 4.0))])
    return _scene("room_door_inner_wall", "a room whose walls are one compound obstacle, a door 3.5 wide in the "
                  "bottom wall and an inner wall hanging from the top wall; start behind the inner wall",
                  (0.0, 0.0, 2 * o + size, 2 * o + size), circles, (o + 3.0, o + 9.0), (o + 9.0, 1.0), scale)


EXAMPLE_BUILDING = {"seed": 1, "rows": 3, "cols": 3, "size": 8.0}


def _named(scene: dict, name: str) -> dict:
    return {**scene, "name": name}


def example_scenes() -> list[dict]:
    """The example scenes shipped in ``scenes/`` (``splinenav scenes`` writes them)."""
    return [_named(building(**EXAMPLE_BUILDING), "building"), _named(serpentine(2), "serpentine"),
            _named(spiral(2), "spiral"), _named(room_two_doors(0), "room-two-doors"),
            _named(issue_room(), "room-door-inner-wall")]


def close_door_batch(scene: dict, path: np.ndarray) -> dict:
    """An obstacle update batch (``splinenav send-obstacles``) that closes the door of ``scene`` nearest to
    the middle of ``path``: a circle touching both jambs."""
    doors = np.array(scene["doors"], dtype=float).reshape(-1, 3)
    middle = path[len(path) // 2]
    d = np.hypot(*(doors[:, :2] - middle).T) if len(doors) else np.zeros(0)
    x, y, width = doors[int(np.argmin(d))]
    return {"seq": 1, "ops": [{"op": "add", "id": "door_closed", "circle": [float(x), float(y),
                                                                            float(0.5 * width + WALL_R * 2)]}]}


def write_examples(folder) -> list:  # noqa: ANN001 - a path
    """Write ``example_scenes`` as scenario files into ``folder``, with ``expect`` from the exact reference
    (``planner_core.optima``), and ``close-door.json``: the batch that closes the building's door on its
    shortest path."""
    import json
    from pathlib import Path

    from planner_core.optima import shortest_path
    from planner_core.world.obstacles import World

    out = []
    for scene in example_scenes():
        world = World(np.array(scene["circles"]), scene["bounds"], scene["robot_radius"])
        found = shortest_path(world, np.array(scene["start"]), np.array(scene["goal"]))
        scene["expect"] = "path" if found is not None else "no_path"
        path = Path(folder) / f"{scene['name']}.json"
        path.write_text(json.dumps(scene, indent=1) + "\n", encoding="utf-8")
        out.append(path)
        if scene["name"] == "building" and found is not None:
            batch = Path(folder) / "close-door.json"
            batch.write_text(json.dumps(close_door_batch(scene, found.path), indent=1) + "\n", encoding="utf-8")
            out.append(batch)
    return out


def generate(family: str, seed: int, scale: float = 1.0) -> dict:
    """One world of ``family`` (see ``FAMILIES``)."""
    if family == "building":
        return building(seed, scale)
    if family == "mixed":
        return building(seed, scale, forest=int(np.random.default_rng(seed + 7919).integers(15, 40)))
    makers = {"serpentine": serpentine, "l_corridor": l_corridor, "spiral": spiral, "room_two_doors": room_two_doors}
    if family not in makers:
        raise ValueError(f"unknown world family {family!r}; expected one of {', '.join(FAMILIES)}")
    return makers[family](seed, scale)


def suite(count: int, seed: int = 0, scales: Sequence[float] = (0.01, 1.0, 1000.0),
          families: Sequence[str] = ("building", "serpentine", "l_corridor", "spiral", "mixed")) -> list[dict]:
    """``count`` worlds: the families in turn, each with its own seed, at the scales in turn."""
    out = []
    for k in range(count):
        fam = families[k % len(families)]
        scene = generate(fam, seed + k, scales[(k // len(families)) % len(scales)])
        scene["name"] = f"{scene['name']}_x{scales[(k // len(families)) % len(scales)]:g}"
        out.append(scene)
    return out


def forest(n: int = 200, size: float = 100.0, seed: int = 200) -> Scenario:
    """Random circles (r 0.5-2.5) in a size x size field, like forest_200, corners kept free."""
    rng = np.random.default_rng(seed)
    circles = []
    while len(circles) < n:
        x, y = rng.uniform(0, size, 2)
        r = rng.uniform(0.5, 2.5)
        if min(np.hypot(x - 2, y - 2), np.hypot(x - size + 2, y - size + 2)) > r + 1.5:
            circles.append([round(float(x), 6), round(float(y), 6), round(float(r), 6)])
    return Scenario(name=f"forest_{n}_seed{seed}", bounds=(0.0, 0.0, size, size), robot_radius=0.5,
                    circles=circles, start=(2.0, 2.0), goal=(size - 2, size - 2))


def free_points(scenario: Scenario, count: int, seed: int) -> np.ndarray:
    """``count`` random points where the robot fits (for query endpoints)."""
    world = World.from_scenario(scenario)
    rng = np.random.default_rng(seed)
    b, rr = np.asarray(scenario.bounds), scenario.robot_radius
    out: list[np.ndarray] = []
    while len(out) < count:
        p = rng.uniform(b[:2] + rr, b[2:] - rr, (count, 2))
        out.extend(p[world.clearance(p) > 2 * rr])
    return np.asarray(out[:count])
