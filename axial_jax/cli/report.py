"""``axial-jax report``: a result directory as one self-contained HTML file."""

from axial_jax.output import report


def register(p):
    """The command's arguments on its subparser ``p``."""
    p.description = ("Write one self-contained HTML report of a result directory: its figures "
                     "embedded, the results table with units (mm, s, N), the configuration and versions.")
    p.add_argument("dir", metavar="DIR", help="result directory holding result.json (and its figures)")
    p.add_argument("--out", metavar="FILE.html", default=None, help="output file (default DIR/report.html)")
    p.set_defaults(func=run)


def run(args):
    out = report.write(args.dir, args.out)
    print(f"wrote {out} ({out.stat().st_size / 1024:.0f} KiB)")
    return 0
