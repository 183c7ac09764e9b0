"""``axial-jax report``: a result directory as one self-contained HTML file."""

from axial_jax.output import report


def run(args):
    out = report.write(args.dir, args.out)
    print(f"wrote {out} ({out.stat().st_size / 1024:.0f} KiB)")
    return 0
