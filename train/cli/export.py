"""``dob export``: write a learned agent's actors as ONNX, normalization folded in.

Examples
--------
``dob export --agent residual --onnx out/onnx/residual``
``dob evaluate --agent out/onnx/residual --scenario test``
"""

from __future__ import annotations

import argparse
from pathlib import Path

from agents.registry import load_agent_seeds
from train.export.onnx_model import export_agent
from train.io.outdir import claim_folder

__all__ = ["add_arguments", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``dob export``."""
    parser.add_argument(
        "--agent", required=True, help="a learned agent: registered name, run folder or seeds"
    )
    parser.add_argument(
        "--onnx",
        type=Path,
        required=True,
        metavar="DIR",
        help="write DIR/seed_<k>.onnx (one per training seed) and DIR/manifest.json",
    )
    parser.add_argument(
        "--trust", action="store_true", help="allow loading a model zip from outside the package"
    )


def run(args: argparse.Namespace) -> int:
    """Export every training seed and print what was written."""
    agents = load_agent_seeds(args.agent, trust=args.trust)
    with claim_folder(args.onnx, field="onnx"):
        manifest = export_agent(agents, args.onnx)
    for s in manifest["seeds"]:
        print(f"  wrote {args.onnx / s['file']} (seed {s['seed']}, sha256 {s['sha256'][:12]})")
    print(f"  wrote {args.onnx / 'manifest.json'}")
    return 0
