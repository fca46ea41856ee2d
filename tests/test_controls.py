"""The controls of docs/replication/RULES.md section 6: random search of the RCGA's budget, the
paper's literal setting, and a fish in vacuum (which only its integrator can move)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from controller_node import GenomeLayout
from evolution_node.optim import GAConfig, OptimizerError, make_optimizer
from fluidfish_lab.grid import Condition, conditions

FLUIDFISH = str(Path(sys.prefix) / "bin" / "fluidfish")


def test_random_search_draws_the_rcgas_initial_distribution_and_keeps_the_best():
    layout = GenomeLayout(2)
    cfg = GAConfig(population=8, generations=3)
    rs, ga = make_optimizer("random", layout, cfg, 5), make_optimizer("rcga", layout, cfg, 5)
    il, ih = layout.init_bounds()
    seen = []
    for _g in range(3):
        x = rs.ask()
        assert x.shape == (8, layout.size) and np.all(x >= il) and np.all(x <= ih)
        f = -np.abs(x).sum(axis=1)
        seen.append((x, f))
        rs.tell(f)
    assert rs.stop() and rs.evaluations == 24
    xs, fs = np.concatenate([s[0] for s in seen]), np.concatenate([s[1] for s in seen])
    assert rs.best_fitness == fs.max() and np.array_equal(rs.best_genome, xs[np.argmax(fs)])
    # Its first population is the RCGA's own initial draw (the same seed, the same box), and
    # it breeds nothing: its next draws are fresh.
    assert np.array_equal(seen[0][0], ga.ask())
    # A function of its seed: told the same fitnesses again, it asks the same genomes.
    again = make_optimizer("random", layout, cfg, 5)
    for x, f in seen:
        assert np.array_equal(again.ask(), x)
        again.tell(f)
    with pytest.raises(OptimizerError):
        again.tell(f)


def test_the_controls_grid_and_the_literal_setting():
    conds = conditions("controls")
    names = [c.name for c in conds]
    assert names[:2] == ["rho1.2-j2-random", "rho998.2-j2-random"]
    assert names[2:] == [
        f"rho{rho:g}-j2-paper-literal" for rho in (1.2, 200, 400, 600, 800, 998.2)
    ]
    physics = Condition(998.2, 2, drag_model="paper", literal=True).physics()
    assert physics["drag_model"] == "paper" and physics["substeps"] == 1
    assert physics["com_correction"] is False


@pytest.mark.parametrize("literal", [False, True])
def test_a_fish_in_vacuum_is_moved_by_its_integrator_only(tmp_path, literal):
    """In vacuum no force acts on the fish from outside: by Newton's law its centre of mass
    cannot move, whatever its joints do. With the centre-of-mass law it does not (to rounding);
    under the paper's literal setting what it moves is its integrator's drift."""
    from fluidfish_lab.analysis.controls import vacuum_distance

    kind = ["controls", "--densities", "998.2"] if literal else ["density", "--densities", "998.2"]
    out = tmp_path / "x"
    p = subprocess.run(
        [FLUIDFISH, "experiment", *kind, "--engine", "mujoco", "--trials", "1",
         "--generations", "3", "--population", "6", "--out", str(out)],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert p.returncode == 0, p.stderr
    name = "rho998.2-j2-paper-literal" if literal else "rho998.2-j2"
    trial = out / name / "trial-00"
    r = json.loads((trial / "result.json").read_text())
    d = vacuum_distance(trial)
    if not literal:
        assert abs(d) < 1e-9, d
    else:
        assert r["condition"]["literal"] is True and np.isfinite(d)


def test_the_controls_numbers_from_a_small_controls_experiment_and_grid(tmp_path):
    """control_runs over a real controls experiment (random search in air and water, the
    literal setting in two fluids) and a real grid: the random search's and the RCGA's final
    distances as their result.json files hold them, the literal fish's distance beside its
    drift in vacuum (vacuum_distance of its own genome), and the literal claims judged by the
    same rules; REPLICATION's controls block renders them."""
    from fluidfish_lab.analysis.control_runs import control_runs
    from fluidfish_lab.analysis.controls import vacuum_distance
    from fluidfish_lab.analysis.report.judged import _controls

    small = ["--engine", "mujoco", "--trials", "2", "--generations", "2", "--population", "6",
             "--densities", "1.2,998.2"]  # fmt: skip
    for kind, out in (("controls", tmp_path / "c"), ("density", tmp_path / "g")):
        p = subprocess.run(
            [FLUIDFISH, "experiment", kind, *small, "--out", str(out)],
            capture_output=True, text=True, timeout=600,
        )  # fmt: skip
        assert p.returncode == 0, p.stderr
    got = control_runs(tmp_path / "c", tmp_path / "g")

    def distances(folder):
        return sorted(
            json.loads(f.read_text())["distance"] for f in folder.glob("trial-*/result.json")
        )

    for rho in ("1.2", "998.2"):
        random = distances(tmp_path / "c" / f"rho{rho}-j2-random")
        rcga = distances(tmp_path / "g" / f"rho{rho}-j2")
        assert got["random"][rho]["random"]["median"] == pytest.approx(np.median(random))
        assert got["random"][rho]["rcga"]["median"] == pytest.approx(np.median(rcga))
        lit = tmp_path / "c" / f"rho{rho}-j2-paper-literal"
        vac = sorted(vacuum_distance(t) for t in sorted(lit.glob("trial-*")))
        assert got["literal"][rho]["vacuum"]["median"] == pytest.approx(np.median(vac))
        assert got["literal"][rho]["distance"]["n"] == 2
    assert set(got["literal_claims"]) == {"1", "2", "3", "6"}
    v = {}
    _controls(got, None, v)
    assert "**Random search of the RCGA's budget**" in v["controls_block"]
    assert (
        "| 998.2 kg/m³ |" in v["controls_block"]
        and "Judged by the same rules" in v["controls_block"]
    )
