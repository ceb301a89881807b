"""`gidrmbo layout [--json]`: print the 40-dim state table (scenes.layout)."""
from __future__ import annotations


def layout_cmd(args) -> int:
    from scenes import layout

    print(layout.layout_json() if args.json else layout.format_table())
    return 0


def register(sub) -> None:
    p = sub.add_parser("layout", help="print the 40-dim state table (names, axes, limits, mirror map)")
    p.add_argument("--json", action="store_true", help="machine-readable JSON instead of a table")
    p.set_defaults(func=layout_cmd)
