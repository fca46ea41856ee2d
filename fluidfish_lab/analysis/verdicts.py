"""Claims 1-8 of the paper judged by docs/replication/RULES.md on an experiment folder of the
paper's grid (`fluidfish experiment all`), every trial's gait measured again from its best
genome (and claim 7's from its generation-100 elite, out of its bag), as RULES section 4 defines
the measures. `judge_grid` returns plain numbers; `write_verdicts` writes rules.json and
rules.md. Claim 4's evidence (part 4b, random search of the same budget) is a control of its
own; without it the claim is reported as not yet judged."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from fluidfish.files import atomic_json

from ..grid import Condition
from . import rules
from .limits import swimming_medians, trial_measures

__all__ = ["load_grid", "judge_grid", "write_verdicts", "MID_MEASURES"]

MID_MEASURES = "rules_midrun.json"
DENSITIES = (1.2, 200.0, 400.0, 600.0, 800.0, 998.2)
#: The paper's "generation 100" (of 250), counted from 0 (as experiment/midrun.py's).
MID_RUN_GENERATION = 99
WATER, AIR = 998.2, 1.2


def _mid_measures(folder: Path) -> dict | None:
    """RULES' measures of a trial's generation-100 elite (from its bag), cached."""
    cache = Path(folder) / MID_MEASURES
    if cache.is_file():
        return json.loads(cache.read_text())
    if not (Path(folder) / "bag").is_dir():
        return None
    result = json.loads((Path(folder) / "result.json").read_text())
    from controller_node import Network
    from evolution_node.evaluator import run_episode
    from fluid_sim_node import SimConfig, open_world

    from ..bags.reader import read_bag
    from .wave import gait_measures

    if result.get("generations", 0) <= MID_RUN_GENERATION:
        return None  # a run shorter than the paper's has no mid-run elite
    bag = read_bag(Path(folder) / "bag")  # every generation's best genome (its statistics)
    m = {s.generation: s for s in bag.stats()}[MID_RUN_GENERATION]
    sim = SimConfig(**bag.run["sim"]).with_(batch_size=1)
    steps = int(bag.run["steps"])
    genome = np.asarray(m.best_genome.values, dtype=float)
    with open_world(sim) as w:
        out = run_episode(
            w, Network(sim.joints, genome[None], sim.target_limit_deg), steps, record=True
        )
    m = gait_measures(out.trajectory.theta[:, 0], sim.time_step) | {
        "distance": float(out.distance[0])
    }
    atomic_json(cache, m)
    return m


def load_grid(out: Path, literal: bool = False, trials: int | None = None) -> dict:
    """{(density, joints): [trial rows]} of the grid's conditions (RCGA, the experiment's drag
    law: the pressure law but in a robustness variant of another; or, literal=True, the paper's
    literal setting of a controls experiment), each row result.json's numbers with RULES'
    measures and the mid-run elite's. `trials`: only the first so many of each condition (the
    robustness study's default row is the grid's first 10)."""
    plan = Path(out) / "experiment.json"
    drag = json.loads(plan.read_text()).get("drag_model") if plan.is_file() else None
    grid: dict = {}
    for path in sorted(Path(out).glob("rho*-j*/trial-*/result.json")):
        r = json.loads(path.read_text())
        c = r["condition"]
        if c.get("algorithm", "rcga") != "rcga" or bool(c.get("literal")) != literal:
            continue
        if not literal and c.get("drag_model", "pressure") != (drag or "pressure"):
            continue
        if trials is not None and r["trial"] >= trials:
            continue
        if not (path.parent / "best_genome.json").is_file():
            continue
        row = {
            "trial": r["trial"],
            "distance": r["distance"],
            "unbend_over_bend": r["unbend_over_bend"],
            "best_distance_first": None,
            "best_distance_last": None,
            **trial_measures(path.parent, r),
        }
        csv = (path.parent / "generations.csv").read_text().splitlines()
        if len(csv) > 2:
            head = csv[0].split(",")
            k = head.index("best_distance")
            row["best_distance_first"] = float(csv[1].split(",")[k])
            row["best_distance_last"] = float(csv[-1].split(",")[k])
        row["mid"] = _mid_measures(path.parent) if c["fluid_density"] in (AIR, WATER) else None
        grid.setdefault((c["fluid_density"], c["joints"]), []).append(row)
    return grid


def _per_condition(make, conds: list, grid: dict) -> tuple[list, list]:
    tests = [(cond, t) for cond in conds for t in make(grid[cond])]
    return tests, rules.judge([t for _, t in tests])


def _mean_lag(lags) -> float:
    """A trial's phase lag, degrees, the mean over its adjacent joint pairs that oscillate; NaN
    when none does (a fish without a wave: counted against claim 2b, RULES section 3)."""
    x = np.asarray(lags, dtype=float)
    return float(np.mean(x[np.isfinite(x)])) if np.isfinite(x).any() else float("nan")


def wave_phases(trials: list) -> list[dict]:
    """The wave as phase (RULES section 3), per adjacent joint pair: the circular mean and
    circular standard deviation over the trials of the pair's phase lag at the front joint's
    frequency, degrees in (-180, 180], positive from head to tail (scipy's circular
    statistics), and how many trials' pair oscillates."""
    from scipy import stats

    lags = np.array([t["phase_lag_deg"] for t in trials], dtype=float)  # (trials, pairs)
    out = []
    for k in range(lags.shape[1]):
        x = lags[:, k][np.isfinite(lags[:, k])]
        if not x.size:
            out.append({"pair": f"{k + 1}-{k + 2}", "n": 0, "mean_deg": None, "sd_deg": None})
            continue
        out.append(
            {
                "pair": f"{k + 1}-{k + 2}",
                "n": int(x.size),
                "mean_deg": float(stats.circmean(x, high=180.0, low=-180.0)),
                "sd_deg": float(stats.circstd(x, high=180.0, low=-180.0)),
            }
        )
    return out


def _shape_tests(trials: list) -> list:
    amp = [t["amplitude_5_95_deg"] for t in trials]
    n = len(trials[0]["unbend_over_bend"])
    return [
        rules.sign_test("2a periodic", [t["periodicity"] for t in trials], 0.5, 0.0),
        rules.sign_test(
            "2b wave head to tail", [_mean_lag(t["phase_lag_deg"]) for t in trials], 0, 1
        ),
        rules.sign_test("2c tail larger", [a[-1] - a[0] for a in amp], 0.0, 1.0),
    ] + [
        rules.sign_test(
            f"3 unbending faster, joint {j + 1}",
            [t["unbend_over_bend"][j] for t in trials],
            1.0,
            0.02,
        )
        for j in range(n)
    ]


def _mwu(what: str, a: list, b: list, margin: float, sign: int) -> rules.Test:
    """Mann-Whitney U of a against b, the claimed direction sign (+1: a larger)."""
    from scipy import stats

    res = stats.mannwhitneyu(a, b, alternative="two-sided")
    p2 = float(res.pvalue)
    effect = sign * (float(np.median(a)) - float(np.median(b)))
    toward = effect > 0
    return rules.Test(
        what,
        len(a) + len(b),
        effect,
        p2 if toward else 1.0,
        p2 if not toward else 1.0,
        effect > margin,
        effect < -margin,
        f"medians {np.median(a):.4g} and {np.median(b):.4g}, U = {res.statistic:g}, p = {p2:.2g}",
    )


def _claim(parts: list[tuple[str, str, rules.Test, str]]) -> dict:
    return {
        "verdict": rules.verdict([o for *_, o in parts]),
        "parts": [
            {
                "part": what,
                "condition": cond,
                "outcome": o,
                "n": t.n,
                "effect": t.effect,
                "detail": t.detail,
            }
            for what, cond, t, o in parts
        ],
    }


def load_random(out: Path | None) -> dict:
    """{density: [final distances]} of the random-search trials of a controls experiment."""
    found: dict = {}
    for path in sorted(Path(out).glob("rho*-j2-random/trial-*/result.json")) if out else []:
        r = json.loads(path.read_text())
        found.setdefault(r["condition"]["fluid_density"], []).append(r["distance"])
    return found


def _name(cond: tuple) -> str:
    """A (density, joints) cell's folder name, as the grid names it."""
    return Condition(cond[0], cond[1]).name


def _density_claims(grid: dict, two: list) -> dict:
    """Claims 1 and 6 (trends over the six fluids) and 2, 3 (each fluid's wave and strokes)."""
    out = {}
    for claim, key, margin in (("1", "distance", None), ("6", "f0", 0.1)):
        x = [c[0] for c in two for _ in grid[c]]
        pick = (lambda t: t["distance"]) if key == "distance" else (lambda t: t["f0_hz"][0])
        y = [pick(t) for c in two for t in grid[c]]
        lo = float(np.median([pick(t) for t in grid[two[0]]]))
        hi = float(np.median([pick(t) for t in grid[two[-1]]]))
        m = 0.01 * abs(hi) if margin is None else margin
        t = rules.trend(claim, x, y, m, -1, lo - hi)
        out[claim] = _claim([(claim, "2 joints, the six fluids", t, rules.judge([t])[0])])
    for claim, part in (("2", slice(0, 3)), ("3", slice(3, None))):
        tests, outcomes = _per_condition(lambda ts, part=part: _shape_tests(ts)[part], two, grid)
        out[claim] = _claim([(t.what, _name(c), t, o) for (c, t), o in zip(tests, outcomes)])
    return out


#: Claim 4's verdict in a robustness variant, which has no random search of its own: part 4a.
CLAIM4_4A_ONLY = (
    "4a only (4b, random search of the same budget, is a control of the default physics)"
)


def _claim4(grid: dict, random: dict | None, variant: bool = False) -> dict | None:
    """Claim 4: the best distance rises (4a) and evolution beats random search (4b). In a
    robustness variant (variant=True: no random search under its physics) the verdict is 4a's,
    and says so in `scope`."""
    four = []
    for rho in (AIR, WATER):
        ts = grid.get((rho, 2), [])
        d = [t["best_distance_last"] - t["best_distance_first"] for t in ts]
        if ts:
            margin = 0.01 * float(np.median([t["best_distance_last"] for t in ts]))
            four.append(
                ("4a best distance rises", _name((rho, 2)), rules.sign_test("4a", d, 0.0, margin))
            )
    for rho in (AIR, WATER):
        evolved = [t["distance"] for t in grid.get((rho, 2), [])]
        drawn = (random or {}).get(rho, [])
        if len(evolved) >= 2 and len(drawn) >= 2:
            margin = 0.01 * float(np.median(evolved))
            test = _mwu("4b", evolved, drawn, margin, +1)
            four.append(("4b evolution beats random search of its budget", _name((rho, 2)), test))
    if not four:
        return None
    outcomes = rules.judge([t for *_, t in four])
    judged = _claim([(w, c, t, o) for (w, c, t), o in zip(four, outcomes)])
    if variant:
        judged["scope"] = CLAIM4_4A_ONLY
    elif not any(w.startswith("4b") for w, *_ in four):
        judged["verdict"] = (
            "not yet judged (4b, random search of the same budget: make replication-controls)"
        )
    return judged


def _topology_claims(water: dict) -> dict:
    """Claims 5 (distance by joints) and 8 (3 against 5 joints, and their shapes), in water."""
    d = {n: [t["distance"] for t in v] for n, v in water.items()}
    m = 0.01 * float(np.median(d[2]))
    tests = [
        ("5a 3 joints farther than 2", _mwu("5a", d[3], d[2], m, +1)),
        ("5b 5 joints less far than 2", _mwu("5b", d[5], d[2], m, -1)),
    ]
    outcomes = rules.judge([t for _, t in tests])
    out = {"5": _claim([(w, "water", t, o) for (w, t), o in zip(tests, outcomes)])}
    amp = {n: [float(np.mean(t["amplitude_5_95_deg"])) for t in water[n]] for n in (3, 5)}
    f0 = {n: [t["f0_hz"][0] for t in water[n]] for n in (3, 5)}
    tests = [
        ("8a 3 joints swing wider than 5", _mwu("8a", amp[3], amp[5], 1.0, +1)),
        ("8b 3 joints slower than 5", _mwu("8b", f0[3], f0[5], 0.1, -1)),
    ]
    shapes = [(t.what, _name((WATER, n)), t) for n in (3, 5) for t in _shape_tests(water[n])]
    all_tests = [t for _, t in tests] + [t for *_, t in shapes]
    outcomes = rules.judge(all_tests)
    parts = [(w, "water", t, o) for (w, t), o in zip(tests, outcomes[:2])]
    parts += [(w, c, t, o) for (w, c, t), o in zip(shapes, outcomes[2:])]
    out["8"] = _claim(parts)
    return out


def _claim7(grid: dict) -> dict | None:
    """Claim 7: the mid-run elite against the final one, paired, in air and water."""
    seven = []
    for rho, parts in ((AIR, ("7a", "7b")), (WATER, ("7c",))):
        ts = [t for t in grid.get((rho, 2), []) if t.get("mid")]
        if len(ts) < 2:
            continue
        margin = 0.01 * float(np.median([t["distance"] for t in ts]))
        for p in parts:
            if p == "7a":
                diff = [t["mid"]["f0_hz"][0] - t["f0_hz"][0] for t in ts]
                test = rules.sign_test(p, diff, 0.0, 0.1, +1)
                seven.append(("7a mid-run elite oscillates faster", _name((rho, 2)), test))
            else:
                diff = [t["mid"]["distance"] - t["distance"] for t in ts]
                test = rules.sign_test(p, diff, 0.0, margin, -1)
                seven.append((f"{p} mid-run elite moves less far", _name((rho, 2)), test))
    if not seven:
        return None
    outcomes = rules.judge([t for *_, t in seven])
    return _claim([(w, c, t, o) for (w, c, t), o in zip(seven, outcomes)])


def judge_literal(grid: dict) -> dict:
    """Claims 1, 6, 2 and 3 by the same rules under the paper's literal setting (a controls
    experiment's literal trials, load_grid(..., literal=True)): its drag law, one engine step
    of 1/60 s, no centre-of-mass law."""
    two = sorted(c for c in grid if c[1] == 2)
    return _density_claims(grid, two) if len(two) > 1 else {}


def judge_grid(grid: dict, random: dict | None = None, variant: bool = False) -> dict:
    """Claims 1-8 by RULES.md: {claim: {"verdict", "parts": [...]}} (JSON-ready). `random`:
    the random search's final distances by density (load_random), claim 4b's control;
    variant=True: a robustness variant, without one of its own (claim 4 on 4a, _claim4)."""
    out: dict = {}
    two = [(rho, 2) for rho in DENSITIES if (rho, 2) in grid]
    if len(two) >= 2:
        out.update(_density_claims(grid, two))
    four = _claim4(grid, random, variant)
    if four is not None:
        out["4"] = four
    water = {n: grid.get((WATER, n), []) for n in (2, 3, 5)}
    if all(len(v) >= 2 for v in water.values()):
        out.update(_topology_claims(water))
    seven = _claim7(grid)
    if seven is not None:
        out["7"] = seven
    return out


def _markdown(judged: dict, trials: dict, swimming: dict, wave: dict) -> str:
    lines = [
        "# Claims 1-8 judged by docs/replication/RULES.md",
        "",
        "Trials per condition: " + ", ".join(f"{_name(k)} {v}" for k, v in sorted(trials.items())),
        "",
        "| claim | verdict | part | condition | outcome | n | effect | detail |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for claim in sorted(judged, key=int):
        c = judged[claim]
        for k, p in enumerate(c["parts"]):
            lines.append(
                f"| {claim if k == 0 else ''} | {c['verdict'] if k == 0 else ''} | {p['part']} | "
                f"{p['condition']} | {p['outcome']} | {p['n']} | {p['effect']:.4g} | "
                f"{p['detail']} |"
            )
    if "scope" in judged.get("4", {}):
        lines += ["", f"Claim 4 is judged on {judged['4']['scope']}."]
    lines += [
        "",
        "How the fish swim (RULES section 4; medians over the trials): the Strouhal number "
        "St = f A / U (efficient swimmers cruise at 0.2-0.4), the stride in body lengths a "
        "beat, and the wave's phase lag per adjacent joint pair (circular mean ± circular SD over "
        "the trials that oscillate, degrees, positive from head to tail).",
        "",
        "| condition | Strouhal | stride | wave, per joint pair |",
        "|---|---|---|---|",
    ]
    for key in sorted(swimming):
        m, pairs = swimming[key], wave.get(key, [])
        lags = "; ".join(
            f"{p['pair']}: {p['mean_deg']:+.0f} ± {p['sd_deg']:.0f} ({p['n']} trials)"
            if p["n"]
            else f"{p['pair']}: none oscillates"
            for p in pairs
        )
        lines.append(
            f"| {_name(key)} | {m['strouhal']:.2f} | {m['stride_body_lengths']:.3f} | {lags} |"
        )
    return "\n".join(lines) + "\n"


def _complete(grid: dict, out: Path, trials: int | None) -> None:
    """RULES section 6: a condition with fewer trials than its plan gets no verdict; refused in
    one line naming the first such condition (judge again when the run has finished)."""
    plan = json.loads((Path(out) / "experiment.json").read_text())
    want = min(plan["trials"], trials) if trials is not None else plan["trials"]
    for key, rows in sorted(grid.items()):
        if len(rows) < want:
            raise ValueError(
                f"{_name(key)} in {out} has {len(rows)} of its {want} trials finished with their "
                "genomes; a partial condition gets no verdict (RULES.md section 6): judge it "
                "when its run has finished"
            )


def write_verdicts(
    out: Path,
    dest: Path,
    controls: Path | None = None,
    trials: int | None = None,
    variant: bool = False,
    replaced_by: Path | None = None,
) -> list[Path]:
    """rules.json and rules.md of the grid in experiment folder `out` (and of the controls
    experiment in `controls`, if given: claim 4b), into `dest`; `trials`: the first so many of
    each condition; variant=True: a robustness variant, which has no random search of its own
    (claim 4 judged on 4a alone); `replaced_by`: another experiment whose conditions replace the
    grid's of the same fluid and joints (the shared torque's row: the grid's fluids, the
    sensitivity study's topologies)."""
    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    grid = load_grid(out, trials=trials)
    _complete(grid, out, trials)
    if replaced_by is not None:
        other = load_grid(replaced_by, trials=trials)
        _complete(other, replaced_by, trials)
        grid |= other
    if not grid:
        raise ValueError(
            f"{out} holds no finished trial with its best genome (best_genome.json) to judge: "
            "trials kept without their genomes must be run again (make robustness-NAME)"
        )
    judged = judge_grid(grid, load_random(controls), variant=variant)
    counts = {k: len(v) for k, v in grid.items()}
    swimming = {k: swimming_medians(v) for k, v in sorted(grid.items())}
    wave = {k: wave_phases(v) for k, v in sorted(grid.items())}
    atomic_json(
        dest / "rules.json",
        {
            "trials": {_name(k): v for k, v in counts.items()},
            "claims": judged,
            "swimming": {_name(k): v for k, v in swimming.items()},
            "wave": {_name(k): v for k, v in wave.items()},
        },
        indent=1,
    )
    (dest / "rules.md").write_text(_markdown(judged, counts, swimming, wave))
    return [dest / "rules.json", dest / "rules.md"]


def main(argv: list[str] | None = None) -> int:
    """`python -m fluidfish_lab.analysis.verdicts EXPERIMENT DEST [--controls DIR | --variant]
    [--trials N]` (make replication-rules, make robustness-rules-NAME)."""
    import argparse

    ap = argparse.ArgumentParser(
        prog="python -m fluidfish_lab.analysis.verdicts",
        description="Claims 1-8 judged by docs/replication/RULES.md on an experiment folder of "
        "the paper's grid (its trials' genomes; their bags for claim 7's mid-run elites, or "
        "the measures cached beside the genomes): DEST/rules.{json,md}.",
    )
    ap.add_argument("experiment", type=Path, help="the grid's experiment folder")
    ap.add_argument("dest", type=Path, help="the folder rules.json and rules.md go to")
    ap.add_argument(
        "--controls",
        type=Path,
        help="the controls experiment (random search: claim 4b); without it claim 4 is 4a's",
    )
    ap.add_argument("--trials", type=int, help="only each condition's first N trials")
    ap.add_argument(
        "--replaced-by",
        type=Path,
        metavar="EXPERIMENT",
        help="another experiment whose conditions replace the grid's of the same fluid and joints",
    )
    ap.add_argument(
        "--variant",
        action="store_true",
        help="a robustness variant: no random search under its physics, claim 4 judged on 4a",
    )
    args = ap.parse_args(argv)
    if args.variant and args.controls is not None:
        ap.error("--variant has no controls of its own: give --controls or --variant, not both")
    if not (args.experiment / "experiment.json").is_file():
        ap.error(f"{args.experiment} is not an experiment folder (no experiment.json)")
    if args.replaced_by is not None and not (args.replaced_by / "experiment.json").is_file():
        ap.error(f"--replaced-by {args.replaced_by} is not an experiment folder")
    if args.trials is not None and args.trials < 2:
        ap.error(f"--trials {args.trials}: a claim's tests need at least 2 trials a condition")
    controls = args.controls if args.controls is not None and args.controls.is_dir() else None
    try:
        paths = write_verdicts(
            args.experiment,
            args.dest,
            controls,
            args.trials,
            variant=args.variant,
            replaced_by=args.replaced_by,
        )
    except ValueError as exc:
        print(f"verdicts: {exc}", file=sys.stderr)
        return 1
    for path in paths:
        print(f"verdicts: {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
