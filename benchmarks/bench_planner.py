"""Planner benchmark: our pipeline vs OMPL RRTConnect and RRT*, against a near-shortest reference.

    python -m benchmarks.bench_planner [--quick] [--seeds N] [--seeds-1000 N] [--json FILE]
                                       [--family-seeds N] [--families NAME ...] [--reuse-refs FILE]

First the hard families of ``benchmarks.worlds.family_world`` (slalom, cup,
slot, low and tall blocks, slab, maze, courtyard, city, forest, spheres and
the two large ones), where ours (the default: the MBPF chains coherent exits,
plain, left, right, over and flank, post-processed cheapest first and the shortest
kept: ``planner.chains``) and
the paper's plain MBPF chain alone, each
with our post-processing, run beside OMPL; then the random worlds. Both
tables say in how many worlds ours kept the plain chain. The families also
run "ours, bare clearance": the default planner with the planning margin and
the tightening's extra margin at 0, keeping only the clearance, as the
reference does; what it gains over "ours" is what the margins cost in length.

On seeded random worlds (``benchmarks.worlds.random_world``) every method
gets the same start, goal, world and clearance. OMPL plans in R^3 inside the
world's bounds with a StateValidityChecker that calls ``World.points_free``
and a custom MotionValidator that calls the exact ``World.segments_free``, so
OMPL's edges are decided exactly like ours. RRTConnect stops at its first
solution; RRT* minimises path length and runs its full budget; both paths are
then simplified (``SimpleSetup.simplifySolution``) and the time reported is
solve + simplify wall time. Every run also reports its process CPU time:
on a shared machine other jobs stretch wall times (ours and RRTConnect's,
but not RRT*'s fixed budget), so the CPU ratio is the steadier comparison.
Every output, ours and OMPL's, is re-checked with ``World.path_free``;
"success" means OK *and* exactly collision-free.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from benchmarks.reference import reference_length
from benchmarks.worlds import FAMILIES, family_world, random_world
from mbpf_uav.planner import PlannerConfig, plan
from mbpf_uav.planner.config import TightenConfig

COUNTS = (10, 100, 300, 1000)
QUICK_COUNTS = (10, 100)
BUDGETS_S = (0.1, 0.5, 2.0)


# --------------------------------------------------------------------------- OMPL


def ompl_plan(world, start, goal, planner: str, budget_s: float):
    """``(ok, points or None, wall_s, cpu_s)`` for OMPL ``planner`` ("RRTConnect" or "RRTstar")."""
    from ompl import base as ob
    from ompl import geometric as og

    space = ob.RealVectorStateSpace(3)
    bounds = ob.RealVectorBounds(3)
    for i in range(3):
        bounds.setLow(i, float(world.bounds.min_m[i]))
        bounds.setHigh(i, float(world.bounds.max_m[i]))
    space.setBounds(bounds)
    si = ob.SpaceInformation(space)

    def valid(state) -> bool:
        return bool(world.points_free(np.array([[state[0], state[1], state[2]]]))[0])

    class ExactMotion(ob.MotionValidator):
        def checkMotion(self, s1, s2, *rest) -> bool:
            a = np.array([[s1[0], s1[1], s1[2]]])
            b = np.array([[s2[0], s2[1], s2[2]]])
            return bool(world.segments_free(a, b)[0])

    si.setStateValidityChecker(valid)
    motion = ExactMotion(si)
    si.setMotionValidator(motion)
    si.setup()
    ss = og.SimpleSetup(si)
    s, g = space.allocState(), space.allocState()
    for i in range(3):
        s[i], g[i] = float(start[i]), float(goal[i])
    ss.setStartAndGoalStates(s, g)
    if planner == "RRTstar":
        ss.setOptimizationObjective(ob.PathLengthOptimizationObjective(si))
        ss.setPlanner(og.RRTstar(si))
    else:
        ss.setPlanner(og.RRTConnect(si))
    t0, c0 = time.perf_counter(), time.process_time()
    solved = ss.solve(budget_s)
    exact = bool(solved) and ss.haveExactSolutionPath()
    pts = None
    if exact:
        ss.simplifySolution(budget_s)
        path = ss.getSolutionPath()
        pts = np.array([[path.getState(i)[j] for j in range(3)] for i in range(path.getStateCount())])
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return exact, pts, wall, cpu


# --------------------------------------------------------------------------- runs


def _reference(world, start, goal, known: tuple | None) -> tuple[float | None, float]:
    """``(reference length m or None, seconds it took)``: computed, or ``known`` from an earlier run's file."""
    if known is not None:
        return known
    t0 = time.perf_counter()
    ref = reference_length(world, start, goal)
    return (None if ref is None else ref[0]), time.perf_counter() - t0


def known_references(path: str | None) -> dict:
    """Reference lengths of an earlier ``--json`` file, by ("n", count, seed) and ("family", name, seed).

    The worlds are seeded and the reference is deterministic, so a rerun of the
    planner side need not wait for the references again (they take most of a
    run: 20-140 s per world at 300-1000 obstacles on the shared machine).
    """
    if not path:
        return {}
    with open(path) as fh:
        doc = json.load(fh)
    out = {("n", r["n"], r["seed"]): (r["ref_m"], r["ref_s"]) for r in doc.get("rows", [])}
    out.update({("family", r["family"], r["seed"]): (r["ref_m"], r["ref_s"]) for r in doc.get("families", [])})
    return out


def run_world(n: int, seed: int, budgets=BUDGETS_S, planners=("RRTConnect", "RRTstar"),
              known: tuple | None = None) -> dict:
    """Every method on one world; lengths are absolute (m), the reference is kept alongside."""
    world, start, goal = random_world(n, seed)
    ref_m, ref_s = _reference(world, start, goal, known)
    row = {"n": n, "seed": seed, "ref_m": ref_m, "ref_s": ref_s, "runs": []}
    t0, c0 = time.perf_counter(), time.process_time()
    res = plan(world, start, goal)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    ok = res.ok and world.path_free(res.final.points)
    row["runs"].append({"method": "ours", "ok": bool(ok), "length_m": res.final.length_m if ok else None,
                        "time_s": wall, "cpu_s": cpu, "stages": {p.stage: [p.length_m, p.time_s] for p in res.stages},
                        "chain": res.chain, "tried": [k for k, _ in res.chains_tried]})
    for planner in planners:
        for b in budgets:
            exact, pts, wall, cpu = ompl_plan(world, start, goal, planner, b)
            free = exact and world.path_free(pts)
            length = float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum()) if free else None
            row["runs"].append({"method": f"{planner}@{b:g}s", "ok": bool(free), "exact_solution": exact,
                                "length_m": length, "time_s": wall, "cpu_s": cpu})
    return row


def _stats(rows: list[dict], method: str) -> dict:
    runs = [(r, x) for r in rows for x in r["runs"] if x["method"] == method]
    ratios = [x["length_m"] / r["ref_m"] for r, x in runs if x["ok"] and r["ref_m"]]
    times = [x["time_s"] for _, x in runs]
    cpus = [x["cpu_s"] for _, x in runs if "cpu_s" in x]
    return {
        "cpu_med": float(np.median(cpus)) if cpus else float("nan"),
        "n": len(runs),
        "success": sum(x["ok"] for _, x in runs) / max(len(runs), 1),
        "len_med": float(np.median(ratios)) if ratios else float("nan"),
        "len_p90": float(np.percentile(ratios, 90)) if ratios else float("nan"),
        "time_med": float(np.median(times)) if times else float("nan"),
    }


def methods_of(rows: list[dict]) -> list[str]:
    seen: list[str] = []
    for r in rows:
        for x in r["runs"]:
            if x["method"] not in seen:
                seen.append(x["method"])
    return seen


def summarise(rows: list[dict]) -> dict:
    """Per obstacle count: each method's statistics, RRT*'s best budget and the targets."""
    out: dict = {}
    for n in sorted({r["n"] for r in rows}):
        sub = [r for r in rows if r["n"] == n]
        stats = {m: _stats(sub, m) for m in methods_of(sub)}
        stars = {m: s for m, s in stats.items() if m.startswith("RRTstar") and np.isfinite(s["len_med"])}
        best = min(stars, key=lambda m: stars[m]["len_med"]) if stars else None
        ours = stats["ours"]
        out[n] = {
            "stats": stats,
            "rrtstar_best": best,
            "ref_time_med": float(np.median([r["ref_s"] for r in sub])),
            "targets": {
                "free_100pct": ours["success"] == 1.0,
                "len_within_3pct": ours["len_med"] <= 1.03,
                "time_le_fifth_rrtstar": (best is not None and ours["time_med"] <= stars[best]["time_med"] / 5.0),
            },
        }
    return out


def table(rows: list[dict]) -> str:
    """The markdown table: one line per obstacle count and method."""
    summ = summarise(rows)
    lines = ["| obstacles | method | worlds | success | length/ref median | length/ref p90 | time median (s) "
             "| ours time / its time | CPU median (s) | ours CPU / its CPU |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for n, s in summ.items():
        ours_t, ours_c = s["stats"]["ours"]["time_med"], s["stats"]["ours"]["cpu_med"]
        for m, st in s["stats"].items():
            mark = " (best RRT*)" if m == s["rrtstar_best"] else ""
            ratio = "" if m == "ours" else f"{ours_t / st['time_med']:.2f}"
            cratio = "" if m == "ours" else f"{ours_c / st['cpu_med']:.2f}"
            lines.append(f"| {n} | {m}{mark} | {st['n']} | {100 * st['success']:.0f} % | {st['len_med']:.4f} "
                         f"| {st['len_p90']:.4f} | {st['time_med']:.3f} | {ratio} | {st['cpu_med']:.3f} | {cratio} |")
    lines.append("")
    for n, s in summ.items():
        t = s["targets"]
        best = s["rrtstar_best"]
        star_t = s["stats"][best]["time_med"] if best else float("nan")
        lines.append(f"- {n} obstacles: RRT* best median length at {best}; ours collision-free 100 %: "
                     f"{_yes(t['free_100pct'])}; median length within 3 %: {_yes(t['len_within_3pct'])} "
                     f"({s['stats']['ours']['len_med']:.4f}); time <= 1/5 of best RRT*: "
                     f"{_yes(t['time_le_fifth_rrtstar'])} (ours/RRT* = {s['stats']['ours']['time_med'] / star_t:.2f}); "
                     f"reference took {s['ref_time_med']:.1f} s median")
    if 100 in summ and 1000 in summ:
        r = summ[1000]["stats"]["ours"]["time_med"] / summ[100]["stats"]["ours"]["time_med"]
        lines.append(f"- ours at 1000 vs 100 obstacles: {r:.1f}x the median time (target <= 10x): {_yes(r <= 10.0)}")
    for n in summ:
        kept = [x.get("chain") for r in rows if r["n"] == n for x in r["runs"] if x["method"] == "ours" and x["ok"]]
        lines.append(f"- {n} obstacles: ours kept the plain MBPF chain in {kept.count('plain')} of {len(kept)} "
                     f"worlds, the coherent-exits chain in {kept.count('exits')}")
    bad = sum(1 for r in rows for x in r["runs"] if x.get("exact_solution") and not x["ok"])
    lines.append(f"- OMPL exact solutions that failed the exact re-check (World.path_free): {bad}")
    stage = _stage_medians(rows)
    if stage:
        lines.append("")
        lines.append("| obstacles | " + " | ".join(f"{k} time (s) / length (m)" for k in stage[next(iter(stage))]) + " |")
        lines.append("|---|" + "---|" * len(stage[next(iter(stage))]))
        for n, st in stage.items():
            lines.append(f"| {n} | " + " | ".join(f"{t:.3f} / {length:.1f}" for length, t in st.values()) + " |")
    return "\n".join(lines)


def _stage_medians(rows):
    out: dict = {}
    for n in sorted({r["n"] for r in rows}):
        stages = [x["stages"] for r in rows if r["n"] == n for x in r["runs"] if x["method"] == "ours"]
        names = list(stages[0]) if stages else []
        out[n] = {k: tuple(float(np.median([s[k][i] for s in stages if k in s])) for i in (0, 1)) for k in names}
    return out


# --------------------------------------------------------------------------- hard families


FAMILY_OMPL = (("RRTConnect", 0.5), ("RRTstar", 2.0))  # OMPL beside ours on the families (planner, budget s)
# ours keeping only the clearance, as the reference does: no planning margin, no extra margin when tightening
BARE_CLEARANCE = PlannerConfig(margin_m=0.0, tighten=TightenConfig(extra_margin_m=0.0))


def _ours(world, start, goal, config: PlannerConfig) -> dict:
    t0, c0 = time.perf_counter(), time.process_time()
    res = plan(world, start, goal, config)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    ok = res.ok and world.path_free(res.final.points)
    mbpf = res.stage("mbpf") if any(p.stage == "mbpf" for p in res.stages) else None
    short = next((p for p in res.stages if p.stage == "shortcut"), None)
    return {"ok": bool(ok), "answered": bool(res.ok), "length_m": res.final.length_m if ok else None, "time_s": wall,
            "cpu_s": cpu,
            "reason": res.reason, "mbpf_free": bool(mbpf is not None and mbpf.collision_free),
            "bridges": None if short is None else short.bridges, "chain": res.chain,
            "tried": [k for k, _ in res.chains_tried]}


def run_family_world(family: str, seed: int, ompl: bool = True, known: tuple | None = None) -> dict:
    """Ours (the default chains, the shortest kept), the plain chain alone (``exits: false``) + our post-processing, ours
    at the bare clearance (``BARE_CLEARANCE``), OMPL; one world."""
    world, start, goal = family_world(family, seed)
    ref_m, ref_s = _reference(world, start, goal, known)
    row = {"family": family, "seed": seed, "ref_m": ref_m, "ref_s": ref_s, "runs": {}}
    row["runs"]["ours"] = _ours(world, start, goal, PlannerConfig())
    row["runs"]["plain MBPF"] = _ours(world, start, goal, PlannerConfig(exits=False))
    row["runs"]["ours, bare clearance"] = _ours(world, start, goal, BARE_CLEARANCE)
    for planner, budget in (FAMILY_OMPL if ompl else ()):
        exact, pts, wall, cpu = ompl_plan(world, start, goal, planner, budget)
        free = exact and world.path_free(pts)
        length = float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum()) if free else None
        row["runs"][f"{planner}@{budget:g}s"] = {"ok": bool(free), "answered": bool(exact), "length_m": length,
                                                 "time_s": wall, "cpu_s": cpu}
    return row


def family_table(rows: list[dict]) -> str:
    """Per family and method: success, exactly safe, length / reference, detour needed, MBPF chain free, time."""
    lines = ["| family | method | worlds | success | exactly safe | length/ref median | length/ref worst "
             "| detour needed | MBPF chain free | plain chain kept | time median (s) | CPU median (s) |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for fam in dict.fromkeys(r["family"] for r in rows):
        sub = [r for r in rows if r["family"] == fam]
        for m in sub[0]["runs"]:
            runs = [(r, r["runs"][m]) for r in sub]
            ratios = [x["length_m"] / r["ref_m"] for r, x in runs if x["ok"] and r["ref_m"]]
            ok = sum(x["ok"] for _, x in runs)
            answered = sum(x["answered"] for _, x in runs)  # paths returned as solutions; ok: those exactly free
            has_ref = sum(1 for r, _ in runs if r["ref_m"])
            detour = [x["bridges"] for _, x in runs if x.get("bridges") is not None]
            mfree = [x["mbpf_free"] for _, x in runs if "mbpf_free" in x]
            kept = [x["chain"] for _, x in runs if x.get("chain") and x["ok"]]
            plain_kept = "-" if not kept else f"{kept.count('plain')}/{len(kept)}"
            lines.append(
                f"| {fam} | {m} | {len(runs)} | {ok}/{has_ref} | {ok}/{answered} "
                f"| {np.median(ratios) if ratios else float('nan'):.3f} | {max(ratios) if ratios else float('nan'):.3f} "
                f"| {'-' if not detour else f'{sum(d > 0 for d in detour)}/{len(detour)}'} "
                f"| {'-' if not mfree else f'{sum(mfree)}/{len(mfree)}'} "
                f"| {plain_kept} "
                f"| {np.median([x['time_s'] for _, x in runs]):.3f} "
                f"| {np.median([x.get('cpu_s', np.nan) for _, x in runs]):.3f} |")
    return "\n".join(lines)


FAMILY_MEDIAN = 1.02  # issue 12's targets per family: median and worst length over the reference ...
FAMILY_WORST = 1.08
DETOUR_SHARE = 0.20  # ... the share of worlds where the detour search was needed, over all families
FAMILY_PEER = "RRTConnect@0.5s"  # ... and median time no more than this peer's on the same worlds


def family_targets(rows: list[dict]) -> str:
    """Issue 12's targets, family by family and over all the family worlds, as lines to print under the table."""
    lines = []
    for fam in dict.fromkeys(r["family"] for r in rows):
        sub = [r for r in rows if r["family"] == fam]
        ratios = [r["runs"]["ours"]["length_m"] / r["ref_m"] for r in sub if r["runs"]["ours"]["ok"] and r["ref_m"]]
        if not ratios:
            lines.append(f"- {fam}: no length against a reference")
            continue
        med, worst = float(np.median(ratios)), max(ratios)
        line = (f"- {fam}: median {med:.3f} (<= {FAMILY_MEDIAN}: {_yes(med <= FAMILY_MEDIAN)}), "
                f"worst {worst:.3f} (<= {FAMILY_WORST}: {_yes(worst <= FAMILY_WORST)})")
        if all(FAMILY_PEER in r["runs"] for r in sub):
            ratio = (np.median([r["runs"]["ours"]["time_s"] for r in sub])
                     / np.median([r["runs"][FAMILY_PEER]["time_s"] for r in sub]))
            line += f", time {ratio:.2f}x {FAMILY_PEER}'s (<= 1: {_yes(ratio <= 1.0)})"
        lines.append(line)
    ours = [r["runs"]["ours"] for r in rows]
    detour = sum(1 for x in ours if (x.get("bridges") or 0) > 0)
    with_ref = [r for r in rows if r["ref_m"]]
    lines.append(f"- all {len(rows)} worlds: exactly safe {sum(x['ok'] for x in ours)}/{sum(x['answered'] for x in ours)}"
                 f", success where the reference found a path {sum(r['runs']['ours']['ok'] for r in with_ref)}"
                 f"/{len(with_ref)}, detour search needed in {detour} ({detour / max(len(rows), 1):.1%}; "
                 f"<= {DETOUR_SHARE:.0%}: {_yes(detour <= DETOUR_SHARE * len(rows))})")
    return "\n".join(lines)


def ours_table(rows: list[dict]) -> str:
    """``--ours-only``: per obstacle count, our success, wall and CPU medians and how the chains went."""
    lines = ["| obstacles | worlds | success | time median (s) | CPU median (s) | CPU max (s) | plain chain kept "
             "| second chain post-processed |", "|---|---|---|---|---|---|---|---|"]
    for n in sorted({r["n"] for r in rows}):
        runs = [x for r in rows if r["n"] == n for x in r["runs"] if x["method"] == "ours"]
        cpu = [x["cpu_s"] for x in runs]
        lines.append(f"| {n} | {len(runs)} | {sum(x['ok'] for x in runs)}/{len(runs)} "
                     f"| {np.median([x['time_s'] for x in runs]):.3f} | {np.median(cpu):.3f} | {max(cpu):.3f} "
                     f"| {sum(x['chain'] == 'plain' for x in runs)}/{len(runs)} "
                     f"| {sum(len(x['tried']) > 1 for x in runs)}/{len(runs)} |")
    return "\n".join(lines)


def _yes(flag: bool) -> str:
    return "met" if flag else "**missed**"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.bench_planner", description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="counts 10 and 100, 3 seeds")
    ap.add_argument("--seeds", type=int, default=None, help="seeds per obstacle count (default 10, quick 3)")
    ap.add_argument("--seeds-1000", type=int, default=10,
                    help="cap on seeds at 1000 obstacles (the reference takes ~1 min per world there)")
    ap.add_argument("--counts", type=int, nargs="+", default=None)
    ap.add_argument("--budgets", type=float, nargs="+", default=list(BUDGETS_S))
    ap.add_argument("--json", default=None, help="write every run to this file")
    ap.add_argument("--ours-only", action="store_true",
                    help="our planner alone: no reference, no OMPL (planning time on the same worlds)")
    ap.add_argument("--reuse-refs", default=None, metavar="JSON",
                    help="take the reference lengths from an earlier --json file (same worlds, same seeds)")
    ap.add_argument("--family-seeds", type=int, default=None, help="seeds per hard family (default 10, quick 3; 0: none)")
    ap.add_argument("--families", nargs="*", default=None, choices=FAMILIES,
                    help="only these hard families, and no random worlds")
    args = ap.parse_args(argv)
    try:
        from ompl import util as ou
    except ImportError as exc:
        print(f"bench_planner: ompl is not importable ({exc}); pip install ompl", file=sys.stderr)
        return 2
    ou.setLogLevel(ou.LOG_NONE)
    ou.RNG.setSeed(20240611)
    counts = args.counts or (QUICK_COUNTS if args.quick else COUNTS)
    seeds = args.seeds or (3 if args.quick else 10)
    rows = []
    known = known_references(args.reuse_refs)
    t_all = time.perf_counter()
    fam_rows = []
    fam_seeds = args.family_seeds if args.family_seeds is not None else (3 if args.quick else 10)
    for fam in (args.families or FAMILIES):
        for seed in range(fam_seeds):
            row = run_family_world(fam, seed, ompl=not args.ours_only,
                                   known=(None, 0.0) if args.ours_only else known.get(("family", fam, seed)))
            fam_rows.append(row)
            print(f"# {fam} seed {seed}: ours {row['runs']['ours']['time_s']:.2f} s "
                  f"{'ok' if row['runs']['ours']['ok'] else 'FAILED'}", file=sys.stderr, flush=True)
    if fam_rows:
        print(f"## Planner on hard families ({fam_seeds} seeds each; "
              f"OMPL {', '.join(f'{p}@{b:g}s' for p, b in FAMILY_OMPL)}; "
              f"{time.perf_counter() - t_all:.0f} s)\n")
        print(family_table(fam_rows))
        print()
        print(family_targets(fam_rows))
        print(flush=True)
    if args.families is not None:
        counts = ()
    for n in counts:
        k = min(seeds, args.seeds_1000) if n >= 1000 else seeds
        for seed in range(k):
            row = run_world(n, seed, tuple(args.budgets), planners=() if args.ours_only else ("RRTConnect", "RRTstar"),
                            known=(None, 0.0) if args.ours_only else known.get(("n", n, seed)))
            rows.append(row)
            ours = row["runs"][0]
            print(f"# {n} obstacles seed {seed}: ours {ours['time_s']:.2f} s "
                  f"{'ok' if ours['ok'] else 'FAILED'}, reference {row['ref_s']:.1f} s", file=sys.stderr, flush=True)
    if not rows:
        if args.json:
            with open(args.json, "w") as fh:
                json.dump({"rows": [], "families": fam_rows, "summary": {}}, fh, indent=1, default=str)
        return 0 if all(r["runs"]["ours"]["ok"] for r in fam_rows) else 1
    print(f"## Planner: ours vs OMPL (counts {list(counts)}, {seeds} seeds"
          f"{f', {args.seeds_1000} at 1000' if 1000 in counts else ''}; budgets {args.budgets} s; "
          f"total {time.perf_counter() - t_all:.0f} s)\n")
    print(ours_table(rows) if args.ours_only else table(rows))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"rows": rows, "families": fam_rows,
                       "summary": {str(k): v for k, v in summarise(rows).items()}}, fh, indent=1, default=str)
    ok = all(x["ok"] for r in rows for x in r["runs"] if x["method"] == "ours")
    ok = ok and all(r["runs"]["ours"]["ok"] for r in fam_rows)
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
