"""``cowalk demo``: the main job. Until the server exists it runs the pulley-ratio design study."""

from __future__ import annotations

import argparse
from pathlib import Path

from cowalk.design_spec import design_load
from cowalk.pulley_ratio import optimize
from cowalk_cli.design import spec_payload
from cowalk_cli.design_plot import draw_design_figure
from cowalk_cli.output import print_table, progress

DEFAULT_OUT_DIR = Path("out")


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``demo`` to the root parser."""
    demo = subparsers.add_parser("demo", help="run the main job (today: the design study)")
    demo.add_argument("--out", type=Path, default=DEFAULT_OUT_DIR, help="folder for figures (default out/)")
    demo.set_defaults(handler=run_demo)


def run_demo(args: argparse.Namespace) -> int:
    """Print the design spec and the optimiser's result and draw the design figure."""
    spec = spec_payload(100.0, 0.6)
    load = design_load()
    result = optimize(load, progress=progress)
    figure = args.out / "design.png"
    progress(f"drawing {figure}")
    draw_design_figure(result, load, figure)
    chosen = result.chosen
    print_table(
        [
            ("design spec hip / knee", f"{spec['hip_spec_nm']:.2f} / {spec['knee_spec_nm']:.2f} N·m"),
            ("J*", f"{result.j_min:.4f}"),
            ("optimal region γa", "{:.3f} – {:.3f}".format(*result.optimal_region.gamma_a)),
            ("optimal region γb", "{:.3f} – {:.3f}".format(*result.optimal_region.gamma_b)),
            (
                "chosen γa, γb",
                f"{chosen.ratios.gamma_a:.3f}, {chosen.ratios.gamma_b:.3f} (J = {chosen.j:.4f})",
            ),
            ("figure", str(figure)),
        ]
    )
    return 0
