"""``python -m tools.fuzz --n 1000 [--family F ...] [--seed S] [--json] [--show K]``: run the
fuzzer's families and print the count of each outcome per family; exit code 1 if any case was not
clean."""
from __future__ import annotations

import argparse
import json
import sys

from tools import fuzz


def main(argv=None) -> int:
    known = fuzz.families()
    p = argparse.ArgumentParser(prog="python -m tools.fuzz", description=__doc__.split("\n\n")[0])
    p.add_argument("--n", type=int, default=1000, help="malformed inputs per family (default 1000)")
    p.add_argument("--family", action="append", choices=sorted(known), help="run only this family (repeatable)")
    p.add_argument("--seed", type=int, default=0, help="seed of the mutations (default 0)")
    p.add_argument("--time-limit", type=float, default=fuzz.TIME_LIMIT_S, help="seconds per case before 'hang'")
    p.add_argument("--json", action="store_true", help="print the table (and the non-clean cases) as JSON")
    p.add_argument("--show", type=int, default=5, help="list up to K non-clean cases per family (default 5)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    args = p.parse_args(argv)
    if args.n < 1:
        p.error("--n: expected a positive number of cases")
    results = []
    for name in args.family or sorted(known):
        results += fuzz.run_family(known[name], args.n, seed=args.seed, time_limit_s=args.time_limit,
                                   progress=not args.quiet)
    table = fuzz.tally(results)
    bad = [r for r in results if r.outcome != "clean"]
    if args.json:
        shown = {}
        for r in bad:
            shown.setdefault(r.family, [])
            if len(shown[r.family]) < args.show:
                shown[r.family].append(fuzz.as_dict(r))
        print(json.dumps({"n": args.n, "seed": args.seed, "table": table, "not_clean": shown}, indent=2))
    else:
        cols = fuzz.OUTCOMES + ("total", "mean_s", "max_s")
        print(f"{'family':<12}" + "".join(f"{c:>14}" for c in cols))
        for fam, row in table.items():
            print(f"{fam:<12}" + "".join(f"{row[c]:>14}" for c in cols))
        for fam in table:
            for r in [r for r in bad if r.family == fam][:args.show]:
                print(f"  {fam} {r.outcome}: {r.label}: {r.message.splitlines()[0] if r.message else ''}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
