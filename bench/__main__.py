"""Run every benchmark module, print a table, write runs/bench.json."""

from __future__ import annotations

import argparse
import importlib
import json
import pkgutil
import sys
import traceback
from pathlib import Path

import bench


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench", description=__doc__)
    parser.add_argument("only", nargs="*", help="module names (e.g. bench_messages); default all")
    parser.add_argument("--out", default="runs/bench.json")
    args = parser.parse_args(argv)
    names = sorted(
        m.name for m in pkgutil.iter_modules(bench.__path__) if m.name.startswith("bench_")
    )
    if args.only:
        names = [n for n in names if n in args.only or n.removeprefix("bench_") in args.only]
    rows: list[dict] = []
    failed = []
    for name in names:
        print(f"== {name}", flush=True)
        try:
            module = importlib.import_module(f"bench.{name}")
            new_rows = module.run()
        except Exception:
            traceback.print_exc()
            failed.append(name)
            continue
        for r in new_rows:
            r.setdefault("module", name)
            print(_fmt(r), flush=True)
        rows.extend(new_rows)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(rows, indent=2))
    print()
    print(f"{'name':<52} {'p50':>10} {'p99':>10} {'unit':<6} {'n':>7}  target")
    for r in rows:
        print(_fmt(r))
    print(f"\nwrote {out} ({len(rows)} figures)")
    if failed:
        print(f"benchmark modules that failed: {', '.join(failed)}", file=sys.stderr)
        return 1
    return 0


def _fmt(r: dict) -> str:
    return (
        f"{r['name']:<52} {r['p50']:>10.3f} {r['p99']:>10.3f} {r['unit']:<6} {r['n']:>7}  "
        f"{r.get('target', '')} {r.get('note', '')}"
    )


if __name__ == "__main__":
    sys.exit(main())
