"""The hand-made baseline of each condition: the best sine gait of a sweep,
OUT/<condition>/gaits.json
(this module owns it)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from fluid_sim_node import SimConfig

from ..analysis.gaits import SWEEP, best_sine_gaits
from ..grid import Condition
from .plan import atomic_json

__all__ = ["gait_baseline"]


def gait_baseline(out: Path, condition: Condition) -> dict:
    """The best sine gait of the sweep (analysis.gaits.SWEEP) for `condition`, over its episode,
    saved as gaits.json once."""
    path = Path(out) / condition.name / "gaits.json"
    if path.exists():
        return json.loads(path.read_text())
    sim = SimConfig(**condition.physics())
    d = best_sine_gaits(sim, condition.steps)
    k = int(np.argmax(d))
    f, p = SWEEP[k]
    result = {
        "gait": f"sine:{f:g}:{p:g}",
        "distance": float(d[k]),
        "sweep": [
            {"gait": f"sine:{a:g}:{b:g}", "distance": float(x)} for (a, b), x in zip(SWEEP, d)
        ],
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_json(path, result)
    return result
