"""`gidrmbo verify DATASET`: every chunk present, decodable and matching its recorded checksum."""
from __future__ import annotations

import sys


def verify(args) -> int:
    from tools.dataset import verify_dataset

    checked, problems, with_checksums = verify_dataset(args.dataset)
    for p in problems:
        print(p)
    if problems:
        print(f"gidrmbo verify: {args.dataset}: {len(problems)} problem(s) in {checked} files checked", file=sys.stderr)
        return 1
    if with_checksums:
        print(f"{args.dataset}: {checked} files checked, all present and matching their checksums")
    else:
        print(f"{args.dataset}: {checked} chunks decoded; no checksums recorded (dataset format version 1)")
    return 0


def register(sub) -> None:
    p = sub.add_parser("verify", help="check a dataset: every chunk present, readable and matching its checksum",
                       description="Compare every file of a dataset's Zarr store with the sha256 recorded when it "
                                   "was written, and decode every chunk. Prints one line per missing or corrupt "
                                   "file; exit code 1 if there is any.")
    p.add_argument("dataset", help="dataset directory (gidrmbo generate)")
    p.set_defaults(func=verify)
