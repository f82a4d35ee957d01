"""The review subcommands and options (argparse), to be wired into ``autoinsert.cli``.

- :func:`add_tree_show_formats` adds ``--format`` and ``-o`` to ``tree show``;
- :func:`add_trace` adds ``trace view`` (replay page), ``trace export``
  (Groot2 ``.btlog``, BT.CPP XML) and ``trace check``;
- :func:`add_run_trace` adds ``--trace FILE`` to ``run`` and
  :func:`run_trace` opens the recorder for it;
- :func:`add_trials_trace` adds ``--trace-failures DIR`` and ``--trace-max N``
  to ``trials`` and :func:`trace_campaign_failures` writes those traces.

Each command is ``func(args) -> int``. Bad input raises ``ValueError`` (a
:class:`~.trace.TraceError` for a trace whose header cannot be read) with one
sentence; a trace broken further on still gives its output, a warning
naming the line, and exit code 1.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
from pathlib import Path
from typing import Any, Iterator

__all__ = ["add_tree_show_formats", "cmd_tree_show", "add_trace", "cmd_trace_view", "cmd_trace_export",
           "cmd_trace_check", "add_run_trace", "run_trace", "add_trials_trace", "trace_campaign_failures"]


def _note(text: str) -> None:
    print(f"autoinsert: {text}", file=sys.stderr)


# -- tree show ---------------------------------------------------------------------------------
def add_tree_show_formats(show_parser: argparse.ArgumentParser) -> None:
    """Give ``tree show`` ``--format`` and ``-o``; it then runs :func:`cmd_tree_show`."""
    from .display import FORMATS

    show_parser.add_argument("--format", choices=FORMATS, default="unicode",
                             help="unicode or ascii text, Graphviz dot, svg or png (need Graphviz's dot), or "
                                  "btcpp-xml (BehaviorTree.CPP v4 / Groot2); default unicode")
    show_parser.add_argument("-o", "--output", default=None, metavar="FILE",
                             help="write to FILE (default: print; png needs a file)")
    show_parser.set_defaults(func=cmd_tree_show)


def cmd_tree_show(args: argparse.Namespace) -> int:
    from ..trees.registry import build_tree, load_params
    from .display import render

    params = load_params(getattr(args, "config", None))
    root = build_tree(args.tree, params)
    fmt = getattr(args, "format", "unicode")
    out = getattr(args, "output", None)
    if fmt == "png" and out is None:
        raise ValueError("--format png writes an image: give the file to write with -o FILE")
    picture = render(root, fmt, params, tree_id=args.tree)
    if out is None:
        sys.stdout.write(picture if isinstance(picture, str) else picture.decode("utf-8"))
        return 0
    p = Path(out)
    if not p.parent.is_dir():
        raise ValueError(f"-o {out!r}: the folder {str(p.parent)!r} does not exist")
    if isinstance(picture, bytes):
        p.write_bytes(picture)
    else:
        p.write_text(picture, encoding="utf-8")
    _note(f"wrote the {args.tree} tree as {fmt} to {out}")
    return 0


# -- trace view / export / check ---------------------------------------------------------------
def add_trace(subparsers: Any) -> argparse.ArgumentParser:
    """Add ``trace`` with ``view``, ``export`` and ``check``."""
    p = subparsers.add_parser("trace", help="look at a recorded trace (autoinsert run --trace FILE)",
                              description="Replay, export or check a tick-by-tick trace of an insertion.")
    sub = p.add_subparsers(dest="trace_command", required=True)
    view = sub.add_parser("view", help="write a self-contained HTML page that replays the trace (works offline)")
    view.add_argument("trace", help="trace file (.jsonl or .jsonl.gz)")
    view.add_argument("-o", "--output", default=None, metavar="HTML",
                      help="page to write (default: the trace's name with .html)")
    view.set_defaults(func=cmd_trace_view)
    export = sub.add_parser("export", help="convert a trace: Groot2's .btlog (FileLogger2) or the BT.CPP tree XML")
    export.add_argument("trace", help="trace file (.jsonl or .jsonl.gz)")
    export.add_argument("--format", choices=("btlog", "btcpp-xml"), default="btlog",
                        help="btlog: Groot2 log replay (default); btcpp-xml: the tree alone")
    export.add_argument("-o", "--output", default=None, metavar="FILE",
                        help="file to write (default: the trace's name with .btlog or .xml)")
    export.set_defaults(func=cmd_trace_export)
    check = sub.add_parser("check", help="check that a trace is whole and summarise it")
    check.add_argument("trace", help="trace file (.jsonl or .jsonl.gz), or a Groot2 log (.btlog) to read back")
    check.add_argument("--json", action="store_true", help="print the summary as JSON")
    check.set_defaults(func=cmd_trace_check)
    return p


def _default_out(trace: str, suffix: str) -> Path:
    p = Path(trace)
    name = p.name
    for ext in (".gz", ".jsonl", ".json"):
        if name.endswith(ext):
            name = name[: -len(ext)]
    return p.with_name(name + suffix)


def _read(path: str) -> Any:
    from .trace import read_trace

    return read_trace(path)


def _broken_warning(trace: Any, wrote: str) -> int:
    if trace.error is None:
        return 0
    _note(f"warning: {trace.error.message}; {wrote} has the {len(trace.ticks)} ticks before the break")
    return 1


def cmd_trace_view(args: argparse.Namespace) -> int:
    from .replay import write_replay

    out = Path(args.output) if args.output else _default_out(args.trace, ".html")
    if not out.parent.is_dir():
        raise ValueError(f"-o {str(out)!r}: the folder {str(out.parent)!r} does not exist")
    trace = _read(args.trace)
    write_replay(trace, out)
    _note(f"wrote the replay page {out} ({len(trace.ticks)} ticks; open it in a browser, no network needed)")
    return _broken_warning(trace, str(out))


def cmd_trace_export(args: argparse.Namespace) -> int:
    suffix = ".btlog" if args.format == "btlog" else ".xml"
    out = Path(args.output) if args.output else _default_out(args.trace, suffix)
    if not out.parent.is_dir():
        raise ValueError(f"-o {str(out)!r}: the folder {str(out.parent)!r} does not exist")
    if args.format == "btlog" and out.suffix != ".btlog":
        raise ValueError(f"-o {str(out)!r}: a Groot2 log must end in .btlog (Groot2 and BT.CPP refuse other names)")
    trace = _read(args.trace)
    if args.format == "btlog":
        from .btlog import write_btlog

        write_btlog(trace, out)
        _note(f"wrote the Groot2 log {out} ({len(trace.ticks)} ticks; open it in Groot2's Log Replay)")
    else:
        from .btcpp import to_btcpp_from_nodes
        from .describe import NodeInfo

        try:
            infos = [NodeInfo.from_json(n) for n in trace.nodes]
            xml = to_btcpp_from_nodes(infos, str(trace.header["tree"].get("name") or "tree")).xml
        except (KeyError, IndexError, TypeError) as exc:
            raise ValueError(f"{args.trace}: the trace's tree cannot be written as BT.CPP XML (a node lacks what "
                             f"its kind needs: {type(exc).__name__} {exc})") from None
        out.write_text(xml, encoding="utf-8")
        _note(f"wrote the tree as BehaviorTree.CPP v4 XML to {out}")
    return _broken_warning(trace, str(out))


def _check_btlog(args: argparse.Namespace) -> int:
    """Read a Groot2 log back (either FileLogger2 layout) and say what it holds."""
    import json

    from .btlog import read_btlog, summary

    try:
        out = {"btlog": args.trace, **summary(read_btlog(args.trace))}
    except OSError as exc:
        raise ValueError(f"cannot read {args.trace!r}: {exc.strerror}") from None
    if args.json:
        print(json.dumps(out))
    else:
        print(f"{args.trace}: {out['layout']}; tree XML {out['xml_bytes']} bytes, {out['transitions']} transitions "
              f"over {out['last_us'] / 1e6:.3f} s")
    return 0


def cmd_trace_check(args: argparse.Namespace) -> int:
    import json

    if str(args.trace).endswith(".btlog"):
        return _check_btlog(args)
    trace = _read(args.trace)
    ticks = trace.ticks
    summary = {
        "trace": args.trace,
        "complete": trace.complete,
        "error": None if trace.error is None else trace.error.message,
        "error_line": None if trace.error is None else trace.error.line,
        "tree": trace.header["tree"].get("name"),
        "nodes": len(trace.nodes),
        "ticks": len(ticks),
        "t_first_s": ticks[0]["t"] if ticks else None,
        "t_last_s": ticks[-1]["t"] if ticks else None,
        "truth": any(t.get("x") is not None for t in ticks),
        "outcome": (trace.end or {}).get("outcome"),
        "meta": trace.header.get("meta"),
    }
    if args.json:
        print(json.dumps(summary))
    else:
        span = f", t = {ticks[0]['t']:.2f} to {ticks[-1]['t']:.2f} s" if ticks else ""
        print(f"{args.trace}: {summary['tree']} tree, {summary['nodes']} nodes, {len(ticks)} ticks{span}"
              f"{', with the simulated truth' if summary['truth'] else ''}")
        o = summary["outcome"]
        if isinstance(o, dict):
            print(f"  outcome: {'inserted' if o.get('success') else 'failed (' + str(o.get('failure_mode')) + ')'}"
                  + (f"; {o['detail']}" if o.get("detail") else ""))
        print("  whole" if trace.complete else f"  BROKEN: {summary['error']}")
    return 0 if trace.complete else 1


# -- run --trace -------------------------------------------------------------------------------
def add_run_trace(run_parser: argparse.ArgumentParser) -> None:
    """Give ``run`` a ``--trace FILE`` option."""
    run_parser.add_argument("--trace", default=None, metavar="FILE",
                            help="record every tick to FILE (JSON Lines; .gz compresses); view it with "
                                 "`autoinsert trace view FILE`")


class _NoTrace:
    observers: tuple[()] = ()
    outcome: Any = None


@contextlib.contextmanager
def run_trace(args: argparse.Namespace, receptacle: Any) -> Iterator[Any]:
    """The recorder for ``run --trace`` (``observers`` empty without it); set ``.outcome`` before leaving.

    ::

        with run_trace(args, rec) as trace:
            out = simulate(..., observers=trace.observers)
            trace.outcome = out
    """
    path = getattr(args, "trace", None)
    if not path:
        yield _NoTrace()
        return
    from .trace import TraceRecorder

    p = Path(path)
    if not p.parent.is_dir():
        raise ValueError(f"--trace {path!r}: the folder {str(p.parent)!r} does not exist")
    meta = {k: getattr(args, k) for k in ("tree", "sim", "seed", "clearance_mm", "config") if hasattr(args, k)}
    if hasattr(args, "misalign"):
        meta["misalign"] = list(args.misalign)
    with TraceRecorder(p, tree=getattr(args, "tree", None), receptacle=receptacle, meta=meta) as rec:
        yield rec
    _note(f"wrote the trace {path} ({rec.ticks} ticks, {rec.bytes_written / 1024:.0f} KiB"
          f"{'' if rec.truth is not None else ', without the simulated truth'})")


# -- trials --trace-failures -------------------------------------------------------------------
def add_trials_trace(trials_parser: argparse.ArgumentParser) -> None:
    """Give ``trials`` ``--trace-failures DIR`` and ``--trace-max N``."""
    from .failures import DEFAULT_MAX_TRACES

    trials_parser.add_argument("--trace-failures", default=None, metavar="DIR",
                               help="after the campaign, re-run its failed trials with a tick-by-tick trace each, "
                                    "written to DIR")
    trials_parser.add_argument("--trace-max", type=int, default=DEFAULT_MAX_TRACES, metavar="N",
                               help=f"trace at most N failed trials (default {DEFAULT_MAX_TRACES}; 0: none)")


def trace_campaign_failures(args: argparse.Namespace, cfg: Any) -> list[dict[str, Any]]:
    """Write the failure traces ``--trace-failures`` asks for (nothing without it); prints where they went."""
    out_dir = getattr(args, "trace_failures", None)
    if not out_dir:
        return []
    from .failures import write_failure_traces

    written = write_failure_traces(args.store, cfg, out_dir, limit=getattr(args, "trace_max", None))
    if written:
        again = sum(1 for w in written if not w["reproduced"])
        _note(f"wrote {len(written)} failure trace(s) to {out_dir}" +
              (f"; {again} re-run(s) did NOT reproduce the stored outcome" if again else ""))
    else:
        _note(f"no failed trial to trace (--trace-failures {out_dir})")
    return written
