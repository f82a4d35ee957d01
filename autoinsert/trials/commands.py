"""The ``autoinsert trials`` and ``autoinsert report`` subcommands (argparse).

Wire them into the main parser with ``add_trials(sub)`` and ``add_report(sub)``;
each sets ``func(args) -> int``. Bad input raises ``ValueError`` with one
sentence (``main()`` prints it and exits 2); a machinery failure mid-campaign
prints a sentence and returns 1; a Ctrl-C returns 130 after saving what is done.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from ..argtypes import count, positive_float

__all__ = ["add_report", "add_trials", "cmd_report", "cmd_trials"]


def add_trials(subparsers: Any) -> argparse.ArgumentParser:
    """Add ``trials``: run (or resume) a Monte-Carlo insertion campaign into a store."""
    from .campaign import DEFAULT_MISALIGN, DEFAULT_TRIAL_FN
    from .executors import EXECUTORS
    from .spec import DISTRIBUTIONS, SIMS

    p = subparsers.add_parser(
        "trials", help="run (or resume) a Monte-Carlo insertion campaign",
        description="Run N seeded insertion trials of TREE with random initial misalignment, storing each as it "
                    "finishes; rerunning the same command resumes (stored trials are skipped).")
    p.add_argument("tree", help="tree name, e.g. exploratory, or a BehaviorTree.CPP v4 XML file (Groot2)")
    p.add_argument("--n", type=count, default=1000, help="trials per sweep point (default 1000)")
    p.add_argument("--sim", choices=SIMS, default=None, help="simulator backend (default kinematic)")
    p.add_argument("--robot", choices=("sim", "vme"), default="sim",
                   help="vme: every trial through the VME link, to an emulator of its own (the 'emulator' "
                        "backend; a campaign never runs on the real arm)")
    p.add_argument("--clearance-mm", default="1", metavar="MM[,MM...]",
                   help="receptacle clearance per axis [mm]; a comma list sweeps (default 1)")
    p.add_argument("--misalign", default=DEFAULT_MISALIGN, metavar="SPEC",
                   help=f"initial misalignment bounds, axis=value+unit (m, cm, mm, um; rad, mrad, deg); "
                        f"default {DEFAULT_MISALIGN!r}")
    p.add_argument("--dist", choices=DISTRIBUTIONS, default="uniform",
                   help="uniform within +-bound (default), or normal with the bound as one standard deviation")
    p.add_argument("--config", default="{}", metavar="JSON|FILE",
                   help="tree parameters: a JSON object, or a YAML/JSON file holding one")
    p.add_argument("--sweep", action="append", default=[], metavar="KEY=V1,V2",
                   help="sweep a tree parameter over values (repeatable; points are the product with clearances)")
    p.add_argument("--seed", type=count, default=0, help="campaign seed; spawns every trial's seed (default 0)")
    p.add_argument("--faults", default=None, metavar="all|KIND[,KIND...]",
                   help="inject one fault per trial at a random tick, of a kind drawn from these ('all': every "
                        "kind the simulator takes; `autoinsert faults` lists them)")
    p.add_argument("--workers", type=count, default=None,
                   help="parallel trials for the local pool, or LocalCluster size for dask without --scheduler "
                        "(default: the core count)")
    p.add_argument("--store", default="trials.db", help="SQLite results store (default trials.db)")
    p.add_argument("--executor", choices=EXECUTORS, default="local", help="where trials run (default local)")
    p.add_argument("--scheduler", default=None, metavar="tcp://HOST:8786",
                   help="Dask scheduler address (--executor dask; without it a LocalCluster is started)")
    p.add_argument("--connect-timeout", type=positive_float, default=5.0, metavar="S",
                   help="seconds to reach the Dask scheduler (default 5)")
    p.add_argument("--trial", default=DEFAULT_TRIAL_FN, metavar="MODULE:FUNC",
                   help=f"trial function, 'package.module:func' or 'file.py:func' (default {DEFAULT_TRIAL_FN})")
    p.add_argument("--retry-errors", action="store_true",
                   help="run again the stored trials whose trial function raised")
    p.add_argument("--rerun", type=count, default=None, metavar="INDEX",
                   help="run trial INDEX alone in this process (every sweep point) and compare with the store")
    p.add_argument("--no-progress", action="store_true", help="no progress bar or lines")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=cmd_trials, after_campaign=None)
    return p


def add_report(subparsers: Any) -> argparse.ArgumentParser:
    """Add ``report``: PNG plots and an index.html of the campaigns in a store."""
    p = subparsers.add_parser("report", help="plots and an HTML summary of a trial store",
                              description="Write PNG plots and an index.html of the campaigns in a trial store.")
    p.add_argument("store", help="SQLite results store written by `autoinsert trials`")
    p.add_argument("-o", "--output", default="report", help="directory to write (default report/)")
    p.add_argument("--campaign", type=count, action="append", default=None, metavar="ID",
                   help="only this campaign (repeatable; default all)")
    p.add_argument("--bins", type=count, default=8, help="bins of misalignment magnitude (default 8)")
    p.add_argument("--json", action="store_true", help="print the written files and summaries as JSON")
    p.set_defaults(func=cmd_report)
    return p


def _tree_config(text: str) -> str:
    """``--config``: JSON text of an object, or a YAML/JSON file holding a mapping; JSON text out."""
    t = text.strip()
    if t.startswith("{"):
        return t
    from pathlib import Path

    from ..robot.model import parse_yaml

    path = Path(t)
    if not path.is_file():
        raise ValueError(f"--config: {text!r} is neither a JSON object nor a readable file")
    try:
        data = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"--config: cannot read {text!r} ({exc})") from None
    raw = parse_yaml(data, f"--config {text!r}", ValueError)
    if raw is None:
        raw = {}
    if not isinstance(raw, dict):
        raise ValueError(f"--config: {text!r} must hold a mapping of tree parameters, got {type(raw).__name__}")
    nested = next((k for k, v in raw.items() if isinstance(v, (dict, list))), None)
    if nested is not None:  # tree parameters are numbers and names; YAML aliases could make a list of millions
        raise ValueError(f"--config: {text!r}: tree parameter {str(nested)[:40]!r} must be a number or a name, "
                         "not a list or a mapping")
    try:
        return json.dumps(raw, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"--config: {text!r} holds values JSON cannot store ({exc})") from None


def _campaign_backend(robot: str, sim: str | None) -> str:
    """The backend a campaign runs on: ``--sim`` (kinematic by default), or with ``--robot vme`` the link to an
    emulator of each trial's own."""
    if robot == "vme":
        if sim not in (None, "emulator"):
            raise ValueError(f"--robot vme runs every trial through the VME link to an emulator of its own; "
                             f"leave out --sim {sim}")
        return "emulator"
    return sim or "kinematic"


def _config_from_args(args: argparse.Namespace):  # -> CampaignConfig
    from .campaign import CampaignConfig
    from .spec import Misalignment, parse_clearances, parse_sweep

    if args.n < 1:
        raise ValueError(f"--n: expected at least 1 trial, got {args.n}")
    return CampaignConfig(
        tree=args.tree,
        sim=_campaign_backend(args.robot, args.sim),
        n=args.n,
        clearances_m=parse_clearances(args.clearance_mm),
        misalignment=Misalignment.parse(args.misalign, args.dist),
        seed=args.seed,
        config_json=_tree_config(args.config),
        sweep=tuple(parse_sweep(s) for s in args.sweep),
        trial_fn=args.trial,
        faults=() if args.faults is None else (args.faults,),
    )


def _pct(x: float | None) -> str:
    return "n/a" if x is None else f"{100 * x:.1f} %"


def _print_summary(tree: str, sim: str, s: dict[str, Any]) -> None:
    lo, hi = s["wilson95"]
    print(f"{tree} on {sim}: {s['successes']} of {s['n']} inserted ({_pct(s['success_rate'])}, "
          f"Wilson 95 % {_pct(lo)} to {_pct(hi)})")
    if s["failure_modes"]:
        print("  failures: " + ", ".join(f"{m} {c}" for m, c in s["failure_modes"].items()))
    print(f"  peak force: max {s['peak_force_max_n']:.0f} N (limit {s['force_limit_n']:.0f} N)")
    if s.get("trials_per_hour_per_core"):
        print(f"  throughput: {s['trials_per_hour_per_core']:.0f} trials per hour per core (each trial's own wall "
              "time; size a cluster by it)")
    if len(s.get("points", [])) > 1:
        for pt in s["points"]:
            lo, hi = pt["wilson95"]
            cfg = f" {json.dumps(pt['config'], sort_keys=True)}" if pt.get("config") else ""
            print(f"  point {pt['point']}: {pt['clearance_mm']:g} mm{cfg}: {pt['successes']}/{pt['n']} "
                  f"({_pct(pt['success_rate'])}, {_pct(lo)} to {_pct(hi)})")
    if s.get("errors"):
        print(f"  {s['errors']} trial(s) raised (failure mode 'fault'; --retry-errors runs them again)")
    if s.get("faults"):
        print("  faults (kind: detected of injected, latency p50/p99 ticks, peak true force after, unsafe):")
        for kind, f in s["faults"].items():
            lat = "-" if f["latency_ticks_p50"] is None else f"{f['latency_ticks_p50']:g}/{f['latency_ticks_p99']:g}"
            print(f"    {kind}: {f['detected']}/{f['injected']}, {lat}, {f['peak_force_after_n']:.0f} N, "
                  f"{f['unsafe']} unsafe")


def cmd_trials(args: argparse.Namespace) -> int:
    """Run the campaign the arguments describe; 0 complete, 130 interrupted, 1 machinery failure."""
    from .campaign import rerun_trial, run_campaign
    from .executors import CampaignError

    cfg = _config_from_args(args)
    if args.executor != "dask" and args.scheduler is not None:
        raise ValueError("--scheduler is for --executor dask")
    if args.workers is not None and args.workers < 1:
        raise ValueError(f"--workers: expected at least 1, got {args.workers}")
    if args.rerun is not None:
        entries = rerun_trial(cfg, args.rerun, args.store)
        if args.json:
            print(json.dumps(entries))
        else:
            for e in entries:
                r = e["result"]
                same = {None: "not in the store", True: "same as stored", False: "DIFFERS from the store"}
                print(f"trial {e['index']} point {e['point']} (seed {e['spec']['seed']}): "
                      f"{'inserted' if r['success'] else r['failure_mode']}, {r['sim_time_s']:.2f} s simulated, "
                      f"peak {r['peak_force_n']:.0f} N; {same[e['matches_store']]}")
        return 0 if all(e["matches_store"] is not False for e in entries) else 1
    try:
        run = run_campaign(cfg, args.store, executor=args.executor, workers=args.workers, scheduler=args.scheduler,
                           connect_timeout_s=args.connect_timeout, progress=not args.no_progress,
                           retry_errors=args.retry_errors)
    except CampaignError as exc:
        print(f"autoinsert: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:  # before the campaign loop took over Ctrl-C (starting up, connecting)
        print("autoinsert: interrupted while starting; the store has every trial finished so far", file=sys.stderr)
        return 130
    if not run.interrupted and args.after_campaign is not None:
        args.after_campaign(args, cfg)  # the CLI's follow-up (review's --trace-failures), if it wired one
    s = dict(run.summary)
    if args.json:
        out = {key: s[key] for key in ("n", "successes", "success_rate", "wilson95", "failure_modes",
                                       "peak_force_max_n")}
        out.update(wall_s=run.wall_s, force_limit_n=s["force_limit_n"], sim_time_mean_s=s["sim_time_mean_s"],
                   trials_per_hour_per_core=s["trials_per_hour_per_core"],
                   errors=s["errors"], campaign_id=run.campaign_id, config_hash=run.config_hash,
                   store=str(args.store), total=run.total, complete=run.complete, interrupted=run.interrupted,
                   ran=run.ran, skipped=run.skipped, points=s["points"])
        if "faults" in s:
            out["faults"] = s["faults"]
        print(json.dumps(out))
    else:
        _print_summary(cfg.tree, cfg.sim, s)
    return 130 if run.interrupted else 0


def cmd_report(args: argparse.Namespace) -> int:
    """Write the report of a store."""
    from .report import write_report

    out = write_report(args.store, args.output, campaigns=args.campaign, bins=max(1, args.bins))
    if args.json:
        print(json.dumps(out))
    else:
        print(f"wrote {len(out['files'])} files to {out['output']} (open {out['index']})")
    return 0
