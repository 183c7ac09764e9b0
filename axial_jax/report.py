"""A run's result directory as one self-contained HTML file, to share or archive.

Generic over any ``result.json`` written by :func:`axial_jax.results.write`
(``identify``, ``compensate``, ``velocity``, ...): its top-level values become
the results table, equal-length lists (per depth, per velocity, per puncture) and
lists of records become tables, each nested object a section (the configuration
among them), ``versions`` the versions table; every PNG figure of the directory
is embedded as base64, so the file needs nothing beside it. Units come from the
mm·s·N suffix of each key (``force_N``, ``k_N_per_mm``, ``velocity_mm_s``). The
same directory gives the same bytes.
"""

import base64
import html
import json
import numbers
from pathlib import Path

from axial_jax import atomic
from axial_jax.errors import InputError

UNITS = (
    ("_N_per_mm2", "N/mm²"),
    ("_Ns_per_mm2", "N·s/mm²"),
    ("_N_per_mm", "N/mm"),
    ("_Ns_per_mm", "N·s/mm"),
    ("_mm_s", "mm/s"),
    ("_per_s", "1/s"),
    ("_percent", "%"),
    ("_deg", "deg"),
    ("_hz", "Hz"),
    ("_kPa", "kPa"),
    ("_mm", "mm"),
    ("_N", "N"),
    ("_s", "s"),
)
"""Key suffix -> unit, longest first; a key with none of them is a count or a ratio."""

SHORT_LIST = 12
"""Lists of plain values up to this length fit in one cell."""

SERIES_MIN = 3
"""Equal-length lists at least this long are shown as columns of one table."""

MAX_COLUMNS = 6
"""Columns per series table; more are split over several tables, so nothing runs off the page."""

STYLE = """
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 1100px; color: #222; }
h1 { font-size: 1.6em; margin-bottom: 0.2em; } h2 { border-bottom: 1px solid #ccc; margin-top: 1.6em; }
.meta { color: #555; } .warn { background: #fff3cd; border: 1px solid #e0c36a; padding: 0.5em 1em; }
table { border-collapse: collapse; margin: 0.5em 0; font-size: 0.92em; }
th, td { border: 1px solid #ccc; padding: 0.2em 0.6em; text-align: left; vertical-align: top; }
th { background: #f0f0f0; overflow-wrap: anywhere; } td.num { text-align: right; font-variant-numeric: tabular-nums; }
figure { display: inline-block; margin: 0.5em; vertical-align: top; }
figure img { max-width: 520px; border: 1px solid #ddd; }
figure.wide img { max-width: 1060px; } figcaption { text-align: center; color: #555; }
"""


def unit(key: str) -> str:
    """The unit a key's suffix names ('' for none)."""
    for suffix, name in UNITS:
        if key.endswith(suffix):
            return name
    return ""


def _format(value) -> str:
    if isinstance(value, bool):
        return "yes" if value else "no"
    if value is None:
        return "—"
    if isinstance(value, numbers.Integral):
        return str(value)
    if isinstance(value, numbers.Real):
        return f"{value:.6g}"
    if isinstance(value, list):
        if len(value) <= SHORT_LIST and all(_plain(v) or _inline(v) for v in value):
            return "[" + ", ".join(_format(v) for v in value) + "]"
        finite = [v for v in value if isinstance(v, numbers.Real) and not isinstance(v, bool)]
        if len(finite) == len(value) and value:
            return f"{len(value)} values in [{_format(min(finite))}, {_format(max(finite))}]"
        return f"{len(value)} items"
    return str(value)


def _plain(value) -> bool:
    return value is None or isinstance(value, (bool, numbers.Real, str))


def _cell(value) -> str:
    numeric = isinstance(value, numbers.Real) and not isinstance(value, bool)
    return f'<td class="num">{_e(_format(value))}</td>' if numeric else f"<td>{_e(_format(value))}</td>"


def _e(text) -> str:
    return html.escape(str(text), quote=True)


def _records(value) -> bool:
    """A non-empty list of JSON objects (one table row each)."""
    return isinstance(value, list) and bool(value) and all(isinstance(v, dict) for v in value)


def _inline(value) -> bool:
    """A short list of plain values, shown in one cell."""
    return isinstance(value, list) and len(value) <= SHORT_LIST and all(_plain(v) for v in value)


def _column(value) -> bool:
    """A list that can be a table column: plain values or short lists, at least SERIES_MIN of them."""
    return (isinstance(value, list) and len(value) >= SERIES_MIN
            and all(_plain(v) or _inline(v) for v in value))


def _layout(obj: dict):
    """An object's key-table rows, its series (keys of equal-length columns), records and sub-objects.

    Columns of one length become one table when they are long, or when three or more
    (two if one holds lists) share the length: the per-depth or per-velocity results
    of a study. Two short lists of one length stay in the key table (a configuration's
    coincidence).
    """
    lengths = {}
    for key, value in obj.items():
        if _column(value):
            lengths.setdefault(len(value), []).append(key)
    nested = lambda keys: any(isinstance(obj[k][0], list) for k in keys)
    series = [keys for n, keys in lengths.items()
              if n > SHORT_LIST or len(keys) >= 3 or (len(keys) == 2 and nested(keys))]
    grouped = {k for keys in series for k in keys}
    rows = [(k, v) for k, v in obj.items()
            if k not in grouped and not _records(v) and not isinstance(v, dict)]
    records = [(k, v) for k, v in obj.items() if _records(v)]
    subs = [(k, v) for k, v in obj.items() if isinstance(v, dict) and v]
    return rows, series, records, subs


def _tabular(obj: dict) -> bool:
    """Whether an object holds tables (series or records) anywhere: then it gets a section of its own."""
    _, series, records, subs = _layout(obj)
    return bool(series or records) or any(_tabular(v) for _, v in subs)


def _flatten(obj, prefix=""):
    """(dotted key, value) of every leaf of a nested object."""
    for key, value in obj.items():
        if isinstance(value, dict) and value:
            yield from _flatten(value, f"{prefix}{key}.")
        else:
            yield f"{prefix}{key}", value


def _heading(title, level) -> str:
    level = min(level, 6)
    return f"<h{level}>{_e(title)}</h{level}>"


def _section(title, obj: dict, level: int, after_rows=()) -> list:
    """A heading and an object's tables; sub-objects without tables are flattened into its key table.

    ``after_rows`` (HTML parts) go right after the key table, before the longer tables.
    """
    rows, series, records, subs = _layout(obj)
    nested = [(k, v) for k, v in subs if _tabular(v)]
    rows += [(f"{k}.{path}", value) for k, v in subs if not _tabular(v) for path, value in _flatten(v)]
    parts = [_heading(title, level)]
    if rows:
        parts.append(_key_table(rows))
    parts += list(after_rows)
    parts += [_series_table(obj, keys[i:i + MAX_COLUMNS]) for keys in series
              for i in range(0, len(keys), MAX_COLUMNS)]
    for key, value in records:
        parts += [_heading(f"{title}: {key}", level + 1), _record_table(value)]
    for key, value in nested:
        parts += _section(f"{title}: {key}", value, level + 1)
    return parts


def _header(key) -> str:
    return f"<th>{_e(key)}" + (f" ({_e(unit(key))})" if unit(key) else "") + "</th>"


def _key_table(pairs) -> str:
    rows = "".join(f"<tr><td>{_e(k)}</td>{_cell(v)}<td>{_e(unit(k.rsplit('.', 1)[-1]))}</td></tr>"
                   for k, v in pairs)
    return f"<table><tr><th>quantity</th><th>value</th><th>unit</th></tr>{rows}</table>"


def _series_table(obj, keys) -> str:
    rows = "".join(f"<tr><td class='num'>{i}</td>" + "".join(_cell(obj[k][i]) for k in keys) + "</tr>"
                   for i in range(len(obj[keys[0]])))
    return f"<table><tr><th>#</th>{''.join(_header(k) for k in keys)}</tr>{rows}</table>"


def _record_table(records) -> str:
    columns = list(dict.fromkeys(k for r in records for k in r))
    cell = lambda v: _cell(v) if _plain(v) or isinstance(v, list) else f"<td>{_e(json.dumps(v))}</td>"
    rows = "".join(f"<tr><td class='num'>{i}</td>" + "".join(cell(r.get(c)) for c in columns) + "</tr>"
                   for i, r in enumerate(records))
    return f"<table><tr><th>#</th>{''.join(_header(c) for c in columns)}</tr>{rows}</table>"


def _figure(path: Path) -> str:
    """A PNG embedded as base64; a wide one (from its header's width and height) gets the full width."""
    raw = path.read_bytes()
    width, height = int.from_bytes(raw[16:20], "big"), int.from_bytes(raw[20:24], "big")
    wide = ' class="wide"' if raw[12:16] == b"IHDR" and width > 1.8 * max(height, 1) else ""
    data = base64.b64encode(raw).decode("ascii")
    return (f'<figure{wide}><img alt="{_e(path.stem)}" src="data:image/png;base64,{data}">'
            f"<figcaption>{_e(path.name)}</figcaption></figure>")


def load(result_dir) -> dict:
    """The result directory's ``result.json``; any problem is an :class:`InputError`."""
    directory = Path(result_dir)
    if not directory.is_dir():
        raise InputError(f"result directory not found: {directory}")
    path = directory / "result.json"
    try:
        result = json.loads(path.read_text())
    except FileNotFoundError:
        raise InputError(f"{directory} has no result.json (is it a result directory?)") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise InputError(f"cannot read {path}: {e}") from None
    if not isinstance(result, dict):
        raise InputError(f"{path} must hold a JSON object")
    return result


def render(result_dir) -> str:
    """The HTML report of a result directory."""
    directory = Path(result_dir)
    result = load(directory)
    title = result.get("command") or directory.resolve().name
    versions = result.get("versions") if isinstance(result.get("versions"), dict) else {}
    warnings = result.get("warnings") if isinstance(result.get("warnings"), list) else []
    figures = sorted(p for p in directory.glob("*.png") if p.is_file())  # not a directory named *.png
    files = sorted(p for p in directory.iterdir()
                   if p.is_file() and p.suffix != ".html" and not p.name.startswith("."))
    top = {k: v for k, v in result.items()
           if not (isinstance(v, dict) and v) and k not in ("warnings", "versions")}

    parts = [
        "<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
        f"<title>axial-jax report: {_e(title)}</title><style>{STYLE}</style></head><body>",
        f"<h1>axial-jax report: {_e(title)}</h1>",
        f'<p class="meta">result directory <code>{_e(directory.resolve())}</code>'
        + (f" · axial_jax {_e(versions.get('axial_jax'))}" if versions.get("axial_jax") else "")
        + (f" · device {_e(result['device'])}" if isinstance(result.get("device"), str) else "")
        + " · units mm, s, N</p>",
    ]
    if warnings:
        parts.append('<div class="warn"><b>Warnings</b><ul>'
                     + "".join(f"<li>{_e(w)}</li>" for w in warnings) + "</ul></div>")
    gallery = ["<h3>Figures</h3>", "<div>" + "".join(_figure(p) for p in figures) + "</div>"]
    parts += _section("Results", top, 2, gallery if figures else ())
    for key, value in result.items():
        if isinstance(value, dict) and value and key != "versions":
            parts += _section(key, value, 2)
    if versions:
        parts += ["<h2>versions</h2>", "<table>" + "".join(
            f"<tr><th>{_e(k)}</th><td>{_e(_format(v))}</td></tr>" for k, v in versions.items()) + "</table>"]
    parts += ["<h2>Files</h2>", "<table><tr><th>file</th><th>size (bytes)</th></tr>" + "".join(
        f"<tr><td>{_e(p.name)}</td><td class='num'>{p.stat().st_size}</td></tr>" for p in files) + "</table>",
        "</body></html>", ""]
    return "\n".join(parts)


def write(result_dir, out=None) -> Path:
    """Write the report atomically (default ``<result_dir>/report.html``) and return its path."""
    text = render(result_dir)
    out = Path(out) if out is not None else Path(result_dir) / "report.html"
    with atomic.writing(out, "w") as f:
        f.write(text)
    return out
