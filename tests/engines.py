"""Both engines under one test: `pytestmark = pytest.mark.usefixtures("each_engine")` in a module
runs each of its tests once per engine (pybullet, mujoco); its helpers build with `sim(**kw)`."""

from __future__ import annotations

import pytest

from fluid_sim_node import ENGINES, SimConfig

_current = [ENGINES[0]]


@pytest.fixture(params=ENGINES)
def each_engine(request):
    """The engine of this run of the test (also what `sim()` builds with)."""
    _current[0] = request.param
    yield request.param
    _current[0] = ENGINES[0]


def sim(**kw) -> SimConfig:
    """A SimConfig on the engine of the test being run."""
    return SimConfig(engine=_current[0], **kw)
