"""Contact-estimation benchmark: point error, face identification and multi-contact flags on the testbed.

The cases, the sensor path and the scoring are in
:mod:`autoinsert.perception.contact_bench` (docs/benchmarks.md says which
figures come from which path). Same as ``autoinsert bench contact``.

    python benchmarks/contact.py [--quick] [--json] [--seed N] [--calibration wrist.json] [--belief gec|nominal]
"""

from __future__ import annotations

import argparse
import sys

from autoinsert.perception.commands import add_bench_contact


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="benchmarks/contact.py", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command")
    add_bench_contact(sub)
    args = parser.parse_args(["contact", *(sys.argv[1:] if argv is None else argv)])
    try:
        return args.func(args)
    except ValueError as exc:
        print(f"benchmarks/contact.py: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
