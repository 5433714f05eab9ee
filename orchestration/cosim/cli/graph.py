"""``cosim graph TOPOLOGY [-o FILE]``: the network as DOT text and a PNG."""

from __future__ import annotations

from pathlib import Path

from cosim.cli.common import check_outputs, load_system, report_problems
from cosim.exit_codes import EXIT_OK

__all__ = ["add_parser", "command"]


def command(args) -> int:
    """Run ``cosim graph``."""
    from cosim.engine.structure.topology import TopologyError
    from cosim.engine.view.graph import draw_png, to_dot
    dot_path = png_path = None
    if args.output:
        out = Path(args.output)
        dot_path, png_path = ((out.with_suffix(".dot"), out) if out.suffix.lower() == ".png"
                              else (out, out.with_suffix(".png")))
        bad = check_outputs((dot_path, "--output", False), (png_path, "--output", False))
        if bad is not None:
            return bad
    try:
        system = load_system(args, args.topology)
    except TopologyError as exc:
        return report_problems(exc)
    dot = to_dot(system)
    if not args.output:
        print(dot, end="")
        return EXIT_OK
    dot_path.parent.mkdir(parents=True, exist_ok=True)
    dot_path.write_text(dot, encoding="utf-8")
    draw_png(system, png_path)
    print(f"wrote {dot_path} and {png_path}")
    return EXIT_OK


def add_parser(sub) -> None:
    """Register ``cosim graph``."""
    p = sub.add_parser("graph", help="the network as DOT text and a PNG",
                       description="Draw a topology's components and connections (bonds marked) "
                                   "as Graphviz DOT text, and as a PNG with -o FILE.png.")
    p.add_argument("topology", metavar="TOPOLOGY", help="topology.json or a shipped name")
    p.add_argument("-o", "--output", metavar="FILE",
                   help="FILE.dot or FILE.png: writes both; default: DOT to stdout")
    p.set_defaults(func=command)
