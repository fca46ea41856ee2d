"""The run's timeline: where episode k lies on sim time, and what its stamps are.

One run is one sim timeline. Episode (generation) k owns the window

    [k T, (k + 1) T),   T = (steps + GAP_STEPS) x dt,

its step t is stamped k T + t dt, and its generation's statistics are stamped at the end of
the window, k T + T - 1 ms, after the episode's last step (t = steps) and before episode k + 1:
so /clock rises over a whole run, a replay shows a pause between two episodes, and the live
stamps of the simulator equal those of the run's bag. Every stamp is an integer of nanoseconds,
rounded once from seconds. The simulator, the evolution node, the bag writer and the bag
reader all stamp and read time through this module.
"""

from __future__ import annotations

__all__ = [
    "GAP_STEPS",
    "ns_of",
    "window_ns",
    "episode_start_ns",
    "step_ns",
    "generation_end_ns",
    "episode_of",
    "sec_nanosec",
]

#: control steps of idle time that follow each episode in its window (1 s at the paper's 60 Hz)
GAP_STEPS = 60
#: ns before the window's end where the generation's statistics are stamped
END_MARGIN_NS = 1_000_000


def ns_of(seconds: float) -> int:
    """Seconds to integer nanoseconds."""
    return int(round(seconds * 1e9))


def sec_nanosec(t_ns: int) -> tuple[int, int]:
    """A stamp of integer nanoseconds as ROS's (sec, nanosec)."""
    sec, nanosec = divmod(int(t_ns), 1_000_000_000)
    return sec, nanosec


def window_ns(steps: int, time_step: float) -> int:
    """T: the length of one episode's window, ns, for episodes of `steps` steps of `time_step`
    s."""
    return ns_of((steps + GAP_STEPS) * time_step)


def episode_start_ns(episode: int, window: int) -> int:
    """Where episode `episode` starts (its step 0), ns."""
    return episode * window


def step_ns(start_ns: int, step: int, time_step: float) -> int:
    """The stamp of step `step` of the episode that starts at `start_ns`."""
    return start_ns + ns_of(step * time_step)


def generation_end_ns(generation: int, window: int) -> int:
    """The stamp of generation `generation`'s statistics and best genome: its window's end."""
    return episode_start_ns(generation, window) + window - END_MARGIN_NS


def episode_of(t_ns: int, window: int) -> int:
    """The episode (generation) whose window holds stamp `t_ns`."""
    return t_ns // window
