"""Where a lockstep step's time goes: the trace points (`fluidfish.trace`) of the simulator and
the controller of one run, merged into one timeline and cut into the chain's segments.

Every step passes the eleven points of `fluidfish.trace.POINTS` in order, alternately in the two
processes, so the time from one point to the next is the segment that the first one opens (the
last, "sim stepped" to "sim publishes" of the next step, is the simulator's bookkeeping). A
transition out of that order (a resent first state, the idle drain between episodes) counts as
"other"; the transition from an episode's last step to the next episode's first state is the
time between episodes (set_genomes, the action's goal and result, the evolution node's work).
The segments of a run add up to its traced time exactly.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fluidfish import trace

__all__ = ["Breakdown", "read", "SEGMENT_NAMES", "WORK_SEGMENTS"]

#: The segments that the in-process run does too (named, as every segment, by the point that
#: opens it): the networks and the physics.
WORK_SEGMENTS = ("ctl read", "sim checked")
#: What each segment is.
SEGMENT_NAMES = {
    "sim publishes": "sim: pack the state, publish (and /clock)",
    "sim published": "delivery sim -> controller (DDS, wake-up, GIL)",
    "ctl woke": "controller: take the state's bytes",
    "ctl took": "controller: parse the state (cdr)",
    "ctl read": "controller: the 30 networks",
    "ctl computed": "controller: pack the command, publish",
    "ctl published": "delivery controller -> sim (DDS, wake-up, GIL)",
    "sim woke": "sim: take the command's bytes",
    "sim took": "sim: parse and check the command",
    "sim checked": "sim: the physics step (fluid, servo, engine)",
    "sim stepped": "sim: bookkeeping to the next state",
}


@dataclass
class Breakdown:
    steps: int  # lockstep steps traced
    episodes: int
    per_step: dict[str, float]  # opening point -> mean s per step
    between: dict[str, float]  # "point -> point" -> mean s per episode gap, in that gap
    other: float  # s per step out of the chain's order
    cpu: dict[str, dict]  # role -> {"cpu_s", "voluntary", "involuntary", "threads": {name: s}}
    #: The physics step ("sim checked" -> "sim stepped", the simulator's episode thread): mean
    #: wall s and mean CPU s of that thread a step (CPU below wall: it waited or was preempted).
    physics: tuple[float, float]

    @property
    def between_episodes(self) -> float:
        """Mean s from an episode's last step to the next one's first state."""
        return float(sum(self.between.values()))

    @property
    def work(self) -> float:
        """s per step of what the in-process run does too: the networks and the physics."""
        return sum(self.per_step[p] for p in WORK_SEGMENTS)

    @property
    def added(self) -> float:
        """s per step that the lockstep adds to the work (every other segment)."""
        return sum(self.per_step.values()) + self.other - self.work

    def rows(self) -> list[tuple[str, float]]:
        """(what, s per step) in the chain's order, each segment named by what it does."""
        return [(SEGMENT_NAMES[p], self.per_step[p]) for p in trace.POINTS]


def _load(directory: Path) -> dict[str, list[dict]]:
    out: dict[str, list[dict]] = {}
    for path in sorted(Path(directory).glob("*.npz")):
        with np.load(path) as z:
            out.setdefault(path.stem.rsplit("-", 1)[0], []).append({k: z[k] for k in z.files})
    return out


def _between_episodes(points, dt, ends) -> tuple:
    """The gap between two episodes, from an episode's last step to the next one's first state:
    which intervals lie in it (bool per interval), their time by transition summed, and how many
    gaps closed."""
    between = np.zeros(len(dt), bool)
    gaps: dict[str, float] = {}
    starts = np.flatnonzero(points == trace.SIM_PUBLISHES)
    closed = 0
    for e in ends:
        later = starts[starts > e]
        if not len(later):
            continue
        closed += 1
        between[e : later[0]] = True
        for i in range(e, later[0]):
            key = f"{trace.NAMES[points[i]]} -> {trace.NAMES[points[i + 1]]}"
            gaps[key] = gaps.get(key, 0.0) + dt[i]
    return between, gaps, closed


def _cpu(z) -> dict:
    """One process's CPU use from its trace file: time, context switches, threads, GC."""
    u = z["usage"]
    return {
        "cpu_s": float(u[0] + u[1]),
        "voluntary": int(u[2]),
        "involuntary": int(u[3]),
        "threads": dict(zip(z["thread_names"].tolist(), z["thread_cpu"].tolist())),
        "gc": z["gc"].tolist(),  # collections, full ones, seconds
    }


def read(directory: str | Path, steps: int) -> Breakdown:
    """The breakdown of one traced run of one simulator/controller pair, `steps` per episode."""
    files = _load(Path(directory))
    for role in ("simulator", "controller"):
        if len(files.get(role, [])) != 1:
            raise ValueError(
                f"{directory}: expected one {role} trace, found {len(files.get(role, []))} "
                "(trace one worker pair; did the nodes exit cleanly?)"
            )
    sim, ctl = files["simulator"][0], files["controller"][0]
    parts = [sim, ctl] + files.get("evolution", [])[:1]
    points = np.concatenate([z["points"] for z in parts]).astype(int)
    times = np.concatenate([z["times"] for z in parts])
    order = np.argsort(times, kind="stable")
    points, times = points[order], times[order]
    k = len(trace.POINTS)
    a, b = points[:-1], points[1:]
    dt = np.diff(times) * 1e-9
    in_chain = (a < k) & (b == (a + 1) % k)
    stepped = np.flatnonzero(points == trace.SIM_STEPPED)
    # The last step of each episode: every `steps`-th "sim stepped" (the final state is not
    # published as a joint state, so the chain goes straight on to the next episode's first).
    ends = stepped[steps - 1 :: steps]
    ends = ends[ends < len(dt)]
    between, gaps, closed = _between_episodes(points, dt, ends)
    total_steps = len(stepped)
    if total_steps == 0:
        raise ValueError(f"{directory}: no lockstep step in the traces")
    per_step = {}
    for code, name in enumerate(trace.POINTS):
        sel = in_chain & ~between & (a == code)
        per_step[name] = float(dt[sel].sum()) / total_steps
    # The physics step from the simulator's own points: each "sim checked" and the next point,
    # its "sim stepped" (same thread).
    sp = sim["points"].astype(int)
    opened = np.flatnonzero((sp[:-1] == trace.SIM_CHECKED) & (sp[1:] == trace.SIM_STEPPED))
    physics = (
        float(np.diff(sim["times"])[opened].mean()) * 1e-9,
        float(np.diff(sim["cpu_times"])[opened].mean()) * 1e-9,
    )
    roles = [("simulator", sim), ("controller", ctl)] + [
        ("evolution", z) for z in files.get("evolution", [])[:1]
    ]
    cpu = {role: _cpu(z) for role, z in roles}
    return Breakdown(
        steps=total_steps,
        episodes=total_steps // steps,
        per_step=per_step,
        between={k: v / closed for k, v in gaps.items()} if closed else {},
        other=float(dt[~in_chain & ~between].sum()) / total_steps,
        cpu=cpu,
        physics=physics,
    )
