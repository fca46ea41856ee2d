"""RCGA / CMA-ES cores and the in-process evaluator (real physics, no ROS)."""

from __future__ import annotations

import numpy as np
import pytest

from controller_node import GenomeLayout
from evolution_node import Evaluator, GAConfig, OptimizerError, make_optimizer
from fluid_sim_node import SimConfig

LAYOUT = GenomeLayout(2)


def sphere(pop):
    """A toy fitness (max 0 at the all-0.5 genome) for operator-level tests."""
    return -np.sum((pop - 0.5) ** 2, axis=1)


def run_toy(opt, gens):
    best = []
    for _ in range(gens):
        opt.tell(sphere(opt.ask()))
        best.append(opt.best_fitness)
    return best


def test_same_seed_bit_identical_and_other_seed_differs():
    cfg = GAConfig(population=20, generations=30)
    a = make_optimizer("rcga", LAYOUT, cfg, seed=11)
    b = make_optimizer("rcga", LAYOUT, cfg, seed=11)
    c = make_optimizer("rcga", LAYOUT, cfg, seed=12)
    run_toy(a, 30), run_toy(b, 30), run_toy(c, 30)
    assert np.array_equal(a.population, b.population) and a.best_fitness == b.best_fitness
    assert not np.array_equal(a.population, c.population)


@pytest.mark.parametrize("algorithm", ["rcga", "cmaes", "ars", "openes"])
def test_the_one_resume_continues_identically_through_state_json(algorithm, tmp_path):
    """A run stopped after 17 of 40 generations, its evaluations saved to state.json and read
    back (evolution_node.state), continues in a new optimiser of the same seed (loop.optimize
    replays them) to exactly the uninterrupted run: every record and the final population."""
    from evolution_node import state
    from evolution_node.loop import Evaluation, optimize

    cfg = GAConfig(population=16, generations=40)

    def toy(genomes, _generation):
        f = sphere(genomes)
        f[3] = np.nan  # a failed evaluation, scored worst
        return Evaluation.of(f, -f, np.isnan(f))

    straight = make_optimizer(algorithm, LAYOUT, cfg, seed=5)
    whole = optimize(straight, toy, 40)
    saved = []
    optimize(
        make_optimizer(algorithm, LAYOUT, cfg, seed=5),
        toy,
        17,
        [lambda g: saved.append(g.evaluation)],
    )
    state.save(tmp_path, saved)
    resumed = make_optimizer(algorithm, LAYOUT, cfg, seed=5)
    again = optimize(resumed, toy, 40, saved=state.load(tmp_path))
    assert again.generations == whole.generations and len(again.generations) == 40
    assert (
        np.array_equal(again.best_genome, whole.best_genome)
        and again.best_fitness == whole.best_fitness
    )
    if algorithm != "cmaes":
        assert np.array_equal(resumed.ask(), straight.ask())
    else:  # (pycma draws its samples from numpy's global generator: compare its distribution)
        assert (
            np.array_equal(resumed.es.mean, straight.es.mean)
            and resumed.es.sigma == straight.es.sigma
        )


def test_elitism_carries_the_elite_genomes_over_bit_for_bit_and_nan_is_worst():
    """Each generation's `elite` best genomes (NaN scored worst) are in the next population,
    unchanged to the bit: what makes the best fitness of a deterministic run never decrease."""
    cfg = GAConfig(
        population=12,
        generations=50,
        elite=3,
        mutation_prob=1.0,
        gene_mutation_rate=1.0,
        mutation_sigma=0.5,
    )
    opt = make_optimizer("rcga", LAYOUT, cfg, seed=3)
    pop = opt.ask()
    for g in range(50):
        f = sphere(pop)
        if g % 7 == 3:
            f[np.argsort(-f)[:2]] = np.nan  # the two best failed: no elites
        opt.tell(f)
        nxt = opt.ask()
        elite = np.argsort(-np.where(np.isnan(f), -np.inf, f), kind="stable")[:3]
        assert not np.isnan(f[elite]).any()
        assert np.array_equal(nxt[:3], pop[elite]), g  # first, in rank order, to the bit
        pop = nxt
    assert np.isfinite(opt.best_fitness)


def test_ask_tell_order_is_enforced():
    opt = make_optimizer("rcga", LAYOUT, GAConfig(population=4, generations=2, elite=1), seed=0)
    with pytest.raises(OptimizerError, match="before ask"):
        opt.tell([0, 0, 0, 0])
    opt.ask()
    with pytest.raises(OptimizerError, match="twice"):
        opt.ask()
    with pytest.raises(OptimizerError, match="3 fitnesses for 4"):
        opt.tell([0, 0, 0])


@pytest.mark.parametrize(
    "kw, words",
    [
        ({"population": 1}, "population"),
        ({"crossover_prob": 1.5}, "crossover_prob"),
        ({"elite": 30}, "elite"),
        ({"mutation_sigma": -1.0}, "mutation_sigma"),
    ],
)
def test_bad_ga_settings(kw, words):
    with pytest.raises(ValueError, match=words):
        GAConfig(**kw)


def test_genes_stay_in_bounds():
    opt = make_optimizer(
        "rcga", LAYOUT, GAConfig(population=10, generations=30, mutation_sigma=2.0), seed=1
    )
    low, high = LAYOUT.bounds()
    for _ in range(30):
        pop = opt.ask()
        assert np.all(pop >= low) and np.all(pop <= high)
        opt.tell(-np.sum(pop**2, axis=1))


def test_zero_genome_holds_straight_and_equal_genomes_score_equal():
    with Evaluator(SimConfig(batch_size=6), steps=120) as ev:
        zero = ev.evaluate(np.tile(LAYOUT.zeros(), (6, 1)), record=True)
        assert np.array_equal(zero.trajectory.theta, np.zeros_like(zero.trajectory.theta))
        assert np.all(zero.fitness == 0.0) and np.all(zero.distance == 0.0)
        g = LAYOUT.random(np.random.default_rng(4))
        same = ev.evaluate(np.tile(g, (6, 1)))
        assert np.all(same.fitness == same.fitness[0]) and same.fitness[0] != 0.0


def test_fitness_is_the_sum_of_displacements():
    with Evaluator(SimConfig(batch_size=3), steps=90) as ev:
        out = ev.evaluate(LAYOUT.random(np.random.default_rng(8), 3), record=True)
    x = out.trajectory.x  # rows t = 0..90, x(0) = 0
    assert np.all(x[0] == 0)
    np.testing.assert_allclose(out.fitness, x.sum(axis=0), rtol=1e-12)
    assert np.array_equal(out.distance, x[-1])


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_short_evolution_in_water_beats_the_initial_population(seed):
    # 20 generations of 30 in water. Margin: the best of 600 evaluated genomes must beat the
    # best of the 30 random ones by 50 %. A pure random search with 20x the samples improves the
    # maximum of this heavy-tailed fitness by about 20-40 % on these seeds; selection must do more.
    # On the MuJoCo world (the experiments' engine; the same physics, about 15x faster here): the
    # ratios are 1.86, 2.38 and 3.70.
    cfg = GAConfig(population=30, generations=20)
    opt = make_optimizer("rcga", LAYOUT, cfg, seed=seed)
    with Evaluator(SimConfig(batch_size=30, engine="mujoco"), steps=300) as ev:
        first = None
        while not opt.stop():
            out = ev.evaluate(opt.ask())
            opt.tell(out.fitness)
            first = out.fitness.max() if first is None else first
    assert first > 0
    assert opt.best_fitness > 1.5 * first


def test_rcga_and_cmaes_get_the_same_budget_and_their_best_rescores_identically():
    cfg = GAConfig(population=30, generations=3)
    with Evaluator(SimConfig(batch_size=30), steps=60) as ev:
        runs = {}
        for algo in ("rcga", "cmaes"):
            opt = make_optimizer(algo, LAYOUT, cfg, seed=7)
            while not opt.stop():
                pop = opt.ask()
                out = ev.evaluate(pop)
                opt.tell(out.fitness)
            runs[algo] = opt
        # The same evaluator scores a genome the same whichever optimiser proposed it.
        g = runs["cmaes"].best_genome
        assert ev.evaluate(np.tile(g, (30, 1))).fitness[0] == runs["cmaes"].best_fitness
    assert runs["rcga"].evaluations == runs["cmaes"].evaluations == 90


@pytest.mark.parametrize("algorithm", ["rcga", "cmaes", "ars", "openes"])
def test_an_infinite_or_nan_fitness_is_never_the_best(algorithm):
    from controller_node import GenomeLayout
    from evolution_node import GAConfig, make_optimizer

    opt = make_optimizer(algorithm, GenomeLayout(2), GAConfig(population=6, generations=3), 1)
    pop = opt.ask()
    opt.tell([1.0, np.inf, np.nan, 2.0, -np.inf, 0.5])
    assert opt.best_fitness == 2.0 and np.array_equal(opt.best_genome, pop[3])


def _generation(g: int, joints: int = 2):
    from evolution_node.loop import Evaluation, Generation, GenerationRecord

    size = GenomeLayout(joints).size
    ev = Evaluation.of(
        [g, g + 0.5, float("nan")], [0.1 * g, 0.2, float("nan")], [False, False, True]
    )
    rec = GenerationRecord(
        g, 3 * (g + 1), g + 0.5, g + 0.25, float(g), 0.2, g + 0.5, tuple([0.25] * size), 1
    )
    return Generation(rec, np.zeros((3, size)), ev, np.ones(size), g + 0.5, 3)


def test_results_resume_keeps_finished_generations_and_refuses_other_settings(tmp_path):
    from evolution_node import state
    from evolution_node.results import COLUMNS, ResultsError, ResultsWriter

    cfg = {"seed": 1, "population": 3, "workers": [], "resume": False}
    w = ResultsWriter(tmp_path / "r", 2, cfg)
    for g in range(3):
        w(_generation(g))
    w.close()
    state.save(tmp_path / "r", w.saved[:2])  # killed after generation 2's row, before its state
    again = ResultsWriter(
        tmp_path / "r", 2, dict(cfg, workers=["/w0", "/w1"], resume=True), resume=True
    )
    assert len(again.saved) == 2 and again.saved[1].fitness[:2].tolist() == [1.0, 1.5]
    assert np.isnan(again.saved[1].fitness[2]) and again.saved[1].diverged.tolist() == [
        False,
        False,
        True,
    ]
    assert again.saved[1].distance[:2].tolist() == [0.1, 0.2]
    again.close()
    lines = (tmp_path / "r" / "generations.csv").read_text().splitlines()
    assert len(lines) == 3 and lines[0] == ",".join(COLUMNS)  # generation 2 is redone
    with pytest.raises(ResultsError, match="seed was 1, now 2"):
        ResultsWriter(tmp_path / "r", 2, dict(cfg, seed=2), resume=True)
    (tmp_path / "empty").mkdir()
    with pytest.raises(ResultsError, match="config.json is missing"):
        ResultsWriter(tmp_path / "empty", 2, cfg, resume=True)
    with pytest.raises(ResultsError, match="not empty"):
        ResultsWriter(tmp_path / "r", 2, cfg)


def test_a_results_folder_of_the_first_state_format_resumes_and_a_damaged_state_is_one_line(
    tmp_path,
):
    """state.json as the evolution node wrote it before saved-state version 2 (`{"fitness": ...}`)
    still resumes (the fitnesses restore the optimiser); a damaged or unknown one is refused
    in one line that names the file."""
    import json

    from evolution_node.results import ResultsError, ResultsWriter

    cfg = {"seed": 1, "population": 3}
    w = ResultsWriter(tmp_path / "r", 2, cfg)
    w(_generation(0))
    w.close()
    (tmp_path / "r" / "state.json").write_text(json.dumps({"fitness": [[0.0, 0.5, float("nan")]]}))
    again = ResultsWriter(tmp_path / "r", 2, cfg, resume=True)
    assert len(again.saved) == 1 and again.saved[0].fitness[1] == 0.5
    again.close()
    for text, words in (
        ("{not json", "cannot read"),
        ('{"format": "fluidfish.state", "version": 9}', "version 9"),
        ('{"format": "fluidfish.state", "version": 2, "generations": [{}]}', "damaged"),
    ):
        (tmp_path / "r" / "state.json").write_text(text)
        with pytest.raises(ResultsError, match=words) as err:
            ResultsWriter(tmp_path / "r", 2, cfg, resume=True)
        assert "\n" not in str(err.value) and "state.json" in str(err.value)


@pytest.mark.parametrize("algorithm", ["ars", "openes"])
def test_the_evolution_strategies_climb_a_linear_slope_and_keep_to_the_box(algorithm):
    """On f(x) = w . x the ES mean must move along the ascent w (scaled per gene by the initial
    range, the units it searches in), whatever the library does inside; every asked genome
    stays in the genome box, and the best genome is the one evaluated (clipped)."""
    cfg = GAConfig(population=30, generations=40)
    opt = make_optimizer(algorithm, LAYOUT, cfg, seed=3)
    low, high = LAYOUT.bounds()
    w = np.random.default_rng(0).standard_normal(LAYOUT.size)
    start = np.asarray(opt.state.mean, float).copy()
    best, best_row = -np.inf, None
    for _ in range(40):
        pop = opt.ask()
        assert np.all(pop >= low) and np.all(pop <= high)
        f = pop @ w
        opt.tell(f)
        if f.max() > best:
            best, best_row = f.max(), pop[np.argmax(f)]
        assert opt.best_fitness == best
    moved = np.asarray(opt.state.mean, float) - start
    il, ih = LAYOUT.init_bounds()
    ascent = w * (ih - il)
    cosine = moved @ ascent / np.linalg.norm(moved) / np.linalg.norm(ascent)
    assert cosine > 0.7, cosine
    assert np.array_equal(opt.best_genome, best_row)


def test_the_evolution_strategies_refuse_an_odd_population_and_calls_out_of_order():
    from fluidfish.params import ConfigError

    with pytest.raises(ConfigError, match="population must be even for ars"):
        make_optimizer("ars", LAYOUT, GAConfig(population=7), 1)
    opt = make_optimizer("openes", LAYOUT, GAConfig(population=6), 1)
    with pytest.raises(OptimizerError, match="before ask"):
        opt.tell(np.zeros(6))
    opt.ask()
    with pytest.raises(OptimizerError, match="twice"):
        opt.ask()
    with pytest.raises(OptimizerError, match="got 5 fitnesses for 6"):
        opt.tell(np.zeros(5))
