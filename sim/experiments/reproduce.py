"""``dobcbf reproduce``: the paper's experiments, trained, analysed and written up.

For each system: train every (method, seed) of the protocol (resuming finished or checkpointed
runs), then write into the output folder the paper-layout tables (``TABLE_FILES``), the
figures, ``results.json`` (every number behind them, merged with the other system's if it is
already there) and ``report.md`` (side by side with the paper's figures). Every number
carries its protocol label.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from dobcbf.sim.experiments import analysis as an
from dobcbf.sim.experiments import figures as figs
from dobcbf.sim.experiments.jobs import DEFAULT_WORKERS, quiet_gp_fits, report_silenced, run_jobs
from dobcbf.sim.experiments.protocol import PAPER, Protocol, job_configs, method_dir
from dobcbf.sim.rl.episode_log import read_episodes


def train_protocol(
    root: Path,
    protocol: Protocol,
    base: dict,
    workers: int = DEFAULT_WORKERS,
    backend: str = "local",
    address: str | None = None,
    progress: bool = True,
) -> list[dict]:
    first, second = job_configs(root, protocol, base)
    done = run_jobs(first, workers, backend, address, progress)
    done += run_jobs(second, workers, backend, address, progress)
    return done


def _runs(root: Path, protocol: Protocol, method) -> dict[int, list[dict]]:
    runs = {}
    for seed in range(protocol.seeds):
        csv = method_dir(root, protocol, method) / f"seed{seed}" / "episodes.csv"
        if csv.exists():
            rows = read_episodes(csv)
            if rows:
                runs[seed] = rows
    return runs


SAC_SETTING_KEYS = (
    "net_arch",
    "train_freq",
    "gradient_steps",
    "learning_starts",
    "intervention_penalty",
    "ent_coef",
    "latency",
)


def _sac_settings(root: Path, protocol: Protocol, method, seeds) -> list[dict]:
    """The distinct SAC settings of a method's runs (from each run's config.json), so that a
    table made of runs trained differently says so."""
    found = []
    for seed in seeds:
        path = method_dir(root, protocol, method) / f"seed{seed}" / "config.json"
        if not path.exists():
            continue
        cfg = json.loads(path.read_text())
        cfg.setdefault("intervention_penalty", 0.0)  # runs from before the option
        cfg.setdefault("latency", 0.0)
        cfg.setdefault("ent_coef", "auto")
        setting = {k: cfg.get(k) for k in SAC_SETTING_KEYS}
        setting["env_params"] = cfg.get("env_params") or {}
        if setting not in found:
            found.append(setting)
    return found


def _settings_text(setting: dict) -> str:
    net = "x".join(str(w) for w in setting.get("net_arch") or [])
    return (
        f"{net} networks, train_freq {setting.get('train_freq')}, gradient_steps "
        f"{setting.get('gradient_steps')}, intervention penalty "
        f"{setting.get('intervention_penalty')}"
        + (f", latency {setting['latency']:g} s" if setting.get("latency") else "")
        + (f", ent_coef {setting['ent_coef']}" if setting.get("ent_coef", "auto") != "auto" else "")
        + "".join(f", env {k}={v}" for k, v in sorted((setting.get("env_params") or {}).items()))
    )


ACTIVITY_KEYS = ("interventions_pct", "infeasible_pct", "rl_at_corner_pct")


def _activity_markdown(res: dict) -> list[str]:
    """The filter-activity table: per block, % of steps modified / QP infeasible / proposal at a
    corner of the policy box (n/a where a run's CSV predates the column)."""

    def cells(values):
        return " / ".join("n/a" if v is None else f"{v:.1f}" for v in values)

    rows = [
        (label, m["filter_activity"])
        for label, m in res["methods"].items()
        if m.get("filter_activity")
    ]
    if not rows:
        return []
    block = rows[0][1]["block"]
    out = [
        f"Filter activity per block of {block} episodes, % of steps (all seeds pooled):",
        "",
        "| method | commands modified | QP infeasible | proposal at a box corner |",
        "|---|---|---|---|",
    ]
    for label, act in rows:
        shares = [cells(act[k]) for k in ACTIVITY_KEYS]
        out.append(f"| {label} | " + " | ".join(shares) + " |")
    return out + [""]


def _mismatch(found: list[dict], expected: dict | None) -> str:
    """The SAC settings in which a method's runs differ from those the protocol asked for
    (e.g. ``--protocol paper --analyse-only`` over runs trained at the fast settings)."""
    if not expected:
        return ""
    diffs = []
    for key in (*SAC_SETTING_KEYS, "env_params"):
        want = expected.get(key)
        want = list(want) if isinstance(want, tuple) else want
        got = sorted({json.dumps(s.get(key)) for s in found} - {json.dumps(want)})
        if want is not None and got:
            diffs.append(f"{key} {', '.join(got)} (asked: {json.dumps(want)})")
    return "; ".join(diffs)


def _run_latency(run: Path) -> float:
    """The latency a run trained with (its ``config.json``; 0 before the option)."""
    path = Path(run) / "config.json"
    return float(json.loads(path.read_text()).get("latency", 0.0)) if path.exists() else 0.0


def _run_env(run: Path, default: str) -> str:
    """The env a run trained in, from its ``config.json`` (e.g. ``unicycle-draft`` for the runs
    made in the draft arena, kept in a ``unicycle`` folder), else ``default``."""
    path = Path(run) / "config.json"
    return json.loads(path.read_text()).get("env", default) if path.exists() else default


def _goal_reach(root: Path, protocol: Protocol, method, seeds) -> dict:
    """Per seed, :func:`dobcbf.sim.experiments.goal_reach.goal_reach` of the run's saved
    policies, read from its ``goal_reach.json`` when that is newer than every policy (else
    evaluated and written there)."""
    from dobcbf.sim.experiments.goal_reach import policies, write_goal_reach

    out = {}
    for seed in seeds:
        run = method_dir(root, protocol, method) / f"seed{seed}"
        found = policies(run)
        if not found:
            continue
        cached = run / "goal_reach.json"
        newest = max(p.stat().st_mtime for p in found.values())
        if not cached.exists() or cached.stat().st_mtime < newest:
            write_goal_reach(run)
        out[seed] = json.loads(cached.read_text())
    return out


def _goal_lines(label: str, reach: dict) -> list[str]:
    """One line per saved policy: the goal-reach share per seed, fixed and noisy starts."""
    names = sorted(
        {n for r in reach.values() for n in r},
        key=lambda n: (n == "final", int(n[2:]) if n[2:].isdigit() else 0),
    )
    lines = []
    for name in names:
        cells = []
        for seed, r in sorted(reach.items()):
            if name in r:
                f, n = r[name]["fixed_start"], r[name]["noisy_start"]
                rates = f"{100 * f['goal_rate']:.0f} % / {100 * n['goal_rate']:.0f} %"
                cells.append(f"seed {seed} {rates} ({f['violating'] + n['violating']} violating)")
        some = next(r[name] for r in reach.values() if name in r)
        when = "final policy" if name == "final" else f"policy after {name[2:]} episodes"
        lines.append(
            f"{label}, {when}: goal reached in {some['fixed_start']['episodes']} "
            "deterministic episodes from the fixed start / from noisy starts (+-"
            f"{some['noisy_start']['start_noise']:g} m): " + "; ".join(cells)
        )
    return lines


def analyse(
    root: Path,
    protocol: Protocol,
    eval_trajectories: bool = True,
    expected_sac: dict | None = None,
    out: Path | None = None,
) -> dict:
    """The results of ``protocol``'s runs under ``root`` (figures written to ``out``, default
    ``root``); ``expected_sac``: the SAC settings asked for, so that runs trained otherwise are
    flagged."""
    from dobcbf.sim.rl.evaluate import evaluate, learned_filter_state
    from dobcbf.sim.rl.train import TrainConfig, make_env

    root = Path(root)
    figdir = Path(out) if out is not None else root
    res = {
        "protocol": protocol.label,
        "seeds": protocol.seeds,
        "episodes": protocol.episodes,
        "block": protocol.block,
        "methods": {},
        "paper": an.PAPER_TABLES.get(protocol.system),
        "paper_claims": an.PAPER_CLAIMS.get(protocol.system),
    }
    from dobcbf.sim.experiments.goal_reach import frozen, policies

    curves, errors, times, paths, snaps = {}, {}, {}, {}, {}
    draw_env = None  # the env the runs trained in (a unicycle run may be the draft arena's)
    for method in protocol.methods:
        runs = _runs(root, protocol, method)
        if not runs:
            continue
        entry = {
            "filter": method.filter,
            "filter_params": method.filter_params(protocol),
            "pretrained": method.pretrain,
            "sac": _sac_settings(root, protocol, method, sorted(runs)),
            "seeds_found": sorted(runs),
            "episodes_found": {s: len(r) for s, r in runs.items()},
            "violations": an.violation_table(runs, protocol.block),
            "returns": an.return_curves(runs),
            "convergence": an.convergence(runs),
            "final": an.final_behaviour(runs),
            "filter_activity": an.filter_activity(runs, protocol.block),
            "estimation_error_rel": an.at_step_marks(runs, "est_error_rel"),
            "estimation_error_abs": an.at_step_marks(runs, "est_error"),
            "time": an.time_per_1000(runs),
            "interventions_per_episode": float(
                np.mean([r["interventions"] for rows in runs.values() for r in rows])
            ),
        }
        asked = {**(expected_sac or {}), **protocol.sac, "env_params": protocol.env_params}
        mismatch = _mismatch(entry["sac"], asked)
        if mismatch and expected_sac is not None:
            entry["sac_mismatch"] = "runs trained with other SAC settings than asked: " + mismatch
        short = {s: n for s, n in entry["episodes_found"].items() if n < protocol.episodes}
        if short or len(runs) < protocol.seeds:
            entry["partial"] = (
                f"PARTIAL: {len(runs)} of {protocol.seeds} seeds, episodes done per seed "
                f"{entry['episodes_found']} of {protocol.episodes}"
            )
        if protocol.system.startswith("unicycle") and eval_trajectories:
            reach = _goal_reach(root, protocol, method, sorted(runs))
            if reach:
                entry["goal_reach"] = reach
        res["methods"][method.label] = entry
        curves[method.label] = entry["returns"]
        errors[method.label] = entry["estimation_error_rel"]
        times[method.label] = entry["time"]["curve"]
        for seed in sorted(runs) if eval_trajectories else []:
            run = method_dir(root, protocol, method) / f"seed{seed}"
            model = run / "model.zip"
            if not model.exists():  # an unfinished run: its last checkpoint
                model = run / "checkpoint" / "model.zip"
            if not model.exists():
                continue

            env_name = _run_env(run, protocol.system)
            draw_env = draw_env or env_name

            def roll(policy, run=run, method=method, env_name=env_name):  # deterministic, filtered
                return evaluate(
                    policy,
                    env_name,
                    method.filter,
                    episodes=1,
                    seed=1000,
                    env_params=protocol.env_params,
                    filter_params=method.filter_params(protocol),
                    filter_state=frozen(learned_filter_state(run, method.filter)),
                    latency=_run_latency(run),
                )[0]

            rec = roll(model)
            paths.setdefault(method.label, []).append(rec["states"])
            for name, snap in policies(run).items():  # e.g. the episode-60 policy
                if name != "final":
                    states = roll(snap)["states"]
                    snaps.setdefault(name, {}).setdefault(method.label, []).append(states)
            keys = ("return", "length", "violated", "interventions", "termination")
            entry.setdefault("eval_final", {})[seed] = {k: rec[k] for k in keys}
            if seed == 0:
                entry["eval_seed0"] = {k: rec[k] for k in keys}
                plant = make_env(TrainConfig(env=protocol.system), filtered=False).unwrapped
                entry["eval_seed0"]["estimation_error_rel"] = an.eval_estimation_errors(
                    plant.model, rec
                )
    sysname = protocol.system
    figures = {}
    if curves:
        figures["training_curves"] = figs.training_curves(
            sysname, curves, protocol.label, figdir / f"fig_{sysname}_training.png"
        ).name
        figures["estimation_error"] = figs.estimation_error(
            sysname, errors, protocol.label, figdir / f"fig_{sysname}_estimation_error.png"
        ).name
        figures["computation_time"] = figs.computation_time(
            sysname, times, protocol.label, figdir / f"fig_{sysname}_time.png"
        ).name
    if paths:
        env = make_env(TrainConfig(env=draw_env or sysname), filtered=False).unwrapped
        seeds = sorted({len(v) for v in paths.values()})
        figures["trajectories"] = figs.trajectories(
            sysname,
            env,
            paths,
            protocol.label,
            figdir / f"fig_{sysname}_trajectories.png",
            title=f"final policies ({'/'.join(map(str, seeds))} seeds), filter on, deterministic",
        ).name
    for name, snap_paths in snaps.items():
        env = make_env(TrainConfig(env=draw_env or sysname), filtered=False).unwrapped
        seeds = sorted({len(v) for v in snap_paths.values()})
        figures[f"trajectories_{name}"] = figs.trajectories(
            sysname,
            env,
            snap_paths,
            protocol.label,
            figdir / f"fig_{sysname}_trajectories_{name}.png",
            title=f"policies after {name[2:]} episodes ({'/'.join(map(str, seeds))} seeds), "
            "filter on, deterministic",
        ).name
    res["figures"] = figures
    gp, dob = res["methods"].get("GP-CBF"), res["methods"].get("DOB-CBF")
    if gp and dob:
        res["gp_over_dob_time_ratio"] = gp["time"]["overall_mean"] / dob["time"]["overall_mean"]
    return res


# Named after the paper's systems (Table 1 unicycle, Table 2 quadrotor), not the env keys.
TABLE_FILES = {"unicycle": "table_unicycle.md", "quadrotor2d": "table_quadrotor.md"}


def table_markdown(system: str, res: dict) -> str:
    n_blocks = max((len(m["violations"]["mean_pct"]) for m in res["methods"].values()), default=0)
    b = res["block"]
    heads = [f"{i * b + 1}~{(i + 1) * b}" for i in range(n_blocks)]
    lines = [
        f"Safety violation rate during training, {system} — measured, {res['protocol']}",
        "",
        "| Training episode | " + " | ".join(heads) + " | violating episodes |",
        "|---|" + "---|" * (n_blocks + 1),
    ]
    for label, m in res["methods"].items():
        v = m["violations"]
        seeds = v.get("seeds_per_block", [])
        full = res.get("seeds", 0)
        cells = [
            f"{x:.1f}%" + (f" ({n} of {full} seeds)" if n < full else "")
            for x, n in zip(v["mean_pct"], seeds)
        ] + [""] * (n_blocks - len(v["mean_pct"]))
        count = f"{v['violating_episodes']}/{v['episodes']}"
        params = m.get("filter_params") or {}
        name = label + (
            " [" + ", ".join(f"{k}={x}" for k, x in params.items()) + "]" if params else ""
        )
        lines.append(f"| {name} | " + " | ".join(cells) + f" | {count} |")
    for label, m in res["methods"].items():
        if m.get("partial"):
            lines.append(f"\n{label}: {m['partial']} (blocks not reached are left empty).")
        if m.get("sac_mismatch"):
            lines.append(f"\n{label}: {m['sac_mismatch']}.")
        if m.get("sac"):
            lines.append(f"\n{label}, SAC: " + "; ".join(_settings_text(x) for x in m["sac"]))
        if m.get("goal_reach"):
            lines += ["\n" + line for line in _goal_lines(label, m["goal_reach"])]
    paper = res.get("paper") or {}
    if paper:
        pb = 50 if system == "unicycle" else 500
        blocks = " | ".join(f"{i * pb + 1}~{(i + 1) * pb}" for i in range(4))
        lines += [
            "",
            f"Paper (5 seeds; blocks of {pb} episodes):",
            "",
            f"| Training episode | {blocks} |",
            "|---|---|---|---|---|",
        ]
        for label, vals in paper.items():
            lines.append(f"| {label} | " + " | ".join(f"{x:.1f}%" for x in vals) + " |")
    return "\n".join(lines) + "\n"


def report_markdown(results: dict, notes: list[str]) -> str:
    out = [
        "# Reproduction of the paper's experiments",
        "",
        "Generated by `dobcbf reproduce`. Every number is labelled with the protocol (seeds x "
        "episodes) it was measured on; the paper's numbers are its 5-seed results.",
        "",
    ]
    for system, res in results.items():
        if not isinstance(res, dict) or "methods" not in res:
            continue
        out += [f"## {system}", "", f"Protocol: **{res['protocol']}**.", ""]
        out.append(table_markdown(system, res))
        out += [
            "",
            "| method | converged by episode (max over seeds) | return and endings, "
            "last 20 episodes | est. error at first / last mark | s per 1000 steps | "
            "filter s per 1000 steps |",
            "|---|---|---|---|---|---|",
        ]
        for label, m in res["methods"].items():
            e = m["estimation_error_rel"]["mean"]
            err = (
                f"{100 * e[0]:.1f}% / {100 * e[-1]:.1f}%"
                if e and e[0] is not None and e[-1] is not None
                else "n/a"
            )
            conv = m["convergence"]["max"]
            fin = m.get("final") or {}
            ends = ", ".join(f"{k} {n}" for k, n in sorted(fin.get("endings", {}).items()))
            final = f"{fin['mean_return']:.2f} ({ends})" if fin else "n/a"
            conv_text = conv if conv is not None else "not converged"
            t = m["time"]
            out.append(
                f"| {label} | {conv_text} | {final} | {err} | {t['overall_mean']:.2f} | "
                f"{t['filter_share_s_per_1000']:.3f} |"
            )
        out.append("")
        out += _activity_markdown(res)
        for label, m in res["methods"].items():
            ev = m.get("eval_seed0")
            if not ev:
                continue
            err = ev.get("estimation_error_rel") or {}
            now, lag = err.get("vs_d_now"), err.get("vs_d_previous_input")
            errs = (
                f"; estimation error {100 * now:.1f}% vs d(x_k, u_k), {100 * lag:.1f}% vs "
                "d(x_k, u_{k-1})"
                if now is not None and lag is not None
                else ""
            )
            out.append(
                f"\n{label}, seed-0 policy evaluated once with its filter: return "
                f"{ev['return']:.2f}, {ev['length']} steps, ended by {ev['termination']}, "
                f"{'violated' if ev['violated'] else 'no violation'}, "
                f"{ev['interventions']} interventions{errs}."
            )
        if "gp_over_dob_time_ratio" in res:
            ratio = res["gp_over_dob_time_ratio"]
            out.append(
                f"\nGP-CBF / DOB-CBF wall time per 1000 steps: **{ratio:.2f}x** "
                "(paper: at least about 3x)."
            )
        if res.get("paper_claims"):
            out.append(f"\nPaper's claims: {res['paper_claims']}")
        out.append("")
        for name, fig in res.get("figures", {}).items():
            out.append(f"![{system} {name}]({fig})")
        out.append("")
    if notes:
        out += ["## Notes", ""] + [f"- {n}" for n in notes] + [""]
    return "\n".join(out)


def write_outputs(root: Path, results: dict, notes: list[str]) -> None:
    root = Path(root)
    path = root / "results.json"
    merged = json.loads(path.read_text()) if path.exists() else {}
    merged.update(results)
    merged["generated_utc"] = time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime())
    path.write_text(json.dumps(merged, indent=2, default=_jsonable))
    for system, res in merged.items():
        if isinstance(res, dict) and "methods" in res:
            (root / TABLE_FILES[system]).write_text(table_markdown(system, res))
    (root / "report.md").write_text(report_markdown(merged, notes))


def _jsonable(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"cannot store {type(value).__name__} in results.json")


def reproduce(
    root,
    protocols: list[Protocol],
    base: dict,
    workers: int = DEFAULT_WORKERS,
    backend: str = "local",
    address: str | None = None,
    train_runs: bool = True,
    progress: bool = True,
    notes: list[str] | None = None,
    runs: Path | None = None,
) -> dict:
    """Train (unless ``train_runs=False``) and analyse ``protocols``; the runs live under
    ``runs`` (default ``root``: ``<runs>/<system>/<method>/seed<N>``), the tables, figures,
    ``results.json`` and ``report.md`` go to ``root``."""
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    run_root = Path(runs) if runs is not None else root
    results, done = {}, []
    if train_runs:  # one pool per phase for all systems: fewer worker start-ups
        phases = [job_configs(run_root, p, base) for p in protocols]
        for jobs in (
            [c for first, _ in phases for c in first],
            [c for _, second in phases for c in second],
        ):
            done += run_jobs(jobs, workers, backend, address, progress)
    with quiet_gp_fits() as quiet:  # evaluating a GP-CBF policy may refit its GPs
        for protocol in protocols:
            results[protocol.system] = analyse(run_root, protocol, expected_sac=base, out=root)
    report_silenced(done + [{"gp_warnings_silenced": quiet["silenced"]}])
    write_outputs(root, results, notes or [])
    return results


__all__ = ["PAPER", "analyse", "reproduce", "train_protocol", "write_outputs"]
