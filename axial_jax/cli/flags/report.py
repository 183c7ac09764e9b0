"""``axial-jax report``'s arguments (:mod:`axial_jax.cli.report`)."""


def register(p):
    """The command's arguments on its subparser ``p``."""
    p.description = ("Write one self-contained HTML report of a result directory: its figures "
                     "embedded, the results table with units (mm, s, N), the configuration and versions.")
    p.add_argument("dir", metavar="DIR", help="result directory holding result.json (and its figures)")
    p.add_argument("--out", metavar="FILE.html", default=None, help="output file (default DIR/report.html)")
