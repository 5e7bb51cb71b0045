"""`safeland bench [mapping|segmentation|all] [--json OUT]`."""

from __future__ import annotations

import argparse
import importlib
import json
import sys
from pathlib import Path
from typing import Any

#: bench name -> "module:function" returning a JSON-able dict keyed by the bench name
BENCHES: dict[str, str] = {
    "mapping": "safeland.bench.mapping:bench_mapping",
    "segmentation": "safeland.bench.segmentation:bench_segmentation",
    "io": "safeland.bench.io:bench_io",
    "logs": "safeland.bench.logs:bench_logs",
}


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add the `bench` command."""
    p = sub.add_parser("bench", help="measure the pipeline's speed on this machine")
    p.add_argument("which", nargs="?", default="all", choices=[*BENCHES, "all"])
    p.add_argument("--json", metavar="OUT", help="write the figures as JSON")
    p.add_argument("--frames", type=int, default=200, help="timed frames (mapping)")
    p.set_defaults(func=run)


def _print_mapping(m: dict[str, Any]) -> None:
    print(
        f"mapping: {m['map_cells'][0]}x{m['map_cells'][1]}x{m['map_cells'][2]} map, "
        f"softmax {m['softmax_shape']}, {m['frames']} frames at {m['altitude_m']:.0f} m, "
        f"{m['observed_cells']} cells observed per frame"
    )
    print(f"  {'stage':<10} {'p50 ms':>8} {'p90 ms':>8}")
    for k, v in m["stages_ms"].items():
        print(f"  {k:<10} {v:8.3f} {m['stages_p90_ms'][k]:8.3f}")
    s = m["step_ms"]
    print(f"  {'step':<10} {s['p50']:8.3f} {s['p90']:8.3f}")
    print(
        f"  memcpy {m['memcpy_gb_s']:.1f} GB/s; step moves {m['bytes_per_step'] / 1e6:.2f} MB "
        f"-> bound {m['bound_ms']:.3f} ms; step / bound = {m['ratio_to_bound']:.2f}x"
    )


def run(args: argparse.Namespace) -> int:
    """Run the chosen benches and print their figures."""
    from safeland.core.errors import SafelandError

    names = list(BENCHES) if args.which == "all" else [args.which]
    result: dict[str, Any] = {}
    for name in names:
        mod_name, fn_name = BENCHES[name].split(":")
        try:
            fn = getattr(importlib.import_module(mod_name), fn_name)
        except ModuleNotFoundError as err:
            if args.which == "all":
                print(f"{name}: not available ({err.name} missing)", file=sys.stderr)
                continue
            raise SafelandError(f"bench {name}: not available ({err.name} missing)") from err
        kwargs = {"frames": args.frames} if name == "mapping" else {}
        out = fn(**kwargs)
        result.update(out)
        if name == "mapping":
            _print_mapping(out["mapping"])
        else:
            print(json.dumps(out, indent=2))
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2) + "\n")
    return 0
