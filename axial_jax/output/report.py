"""A run's result directory as one self-contained HTML file, to share or archive.

Generic over any ``result.json`` written by :func:`axial_jax.output.results.write`. The page
leads with the answer (the headline numbers of that command, with units and
intervals: :func:`headline`), then the figures, then every result (top-level values
in a table, equal-length lists as columns, lists of records and tables of records
as tables), then the configuration, the run's date, commit and versions. Names are
readable ("k", "wall time") with the JSON key beside them; units come from the
mm·s·N suffix of each key (``force_N``, ``k_N_per_mm``, ``velocity_mm_s``) or of
the object holding it (``k_summary_N_per_mm.mean``). Every PNG figure of the
directory is embedded as base64, so the file needs nothing beside it. The same
directory gives the same bytes.
"""

import base64
import fnmatch
import html
import json
import math
import numbers
from pathlib import Path

from axial_jax import inputs
from axial_jax.errors import InputError
from axial_jax.output import atomic

UNITS = (
    ("_N_per_mm2", "N/mm²"),
    ("_Ns_per_mm2", "N·s/mm²"),
    ("_N_per_mm", "N/mm"),
    ("_Ns_per_mm", "N·s/mm"),
    ("_per_mm", "1/mm"),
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

NAMES = {
    "k": "k, elastic coefficient", "c": "c, damping coefficient", "wall": "wall time", "compile": "compile time",
    "diagnostics": "fit and intervals time", "rollout_steps_per_s": "rollout-steps per second",
    "r2": "R²", "force_r2": "force R²", "deformation_r2": "deformation R²", "ci95": "95 % interval",
    "std": "standard deviation", "rms": "RMS", "kc_correlation": "k–c correlation", "config": "configuration",
    "scene": "scene", "pso": "swarm (PSO)", "cspso": "CS-PSO", "fit": "fit",
}
"""Readable names of key stems (the key without its unit suffix), where the plain words would not do."""

CONFIGURATION = {"config", "scene", "study", "controller", "trial_config", "cohort", "nominal", "protocol",
                 "objective", "bounds", "reference", "source", "paper", "parameter_set", "positioning_config",
                 "depth_config"}
"""Top-level objects that describe how the run was set up: shown after the results."""

META = ("versions", "warnings", "command", "created")

FIGURES = {
    "convergence.png": "Convergence of the swarms (Fig. 7a)", "trajectories.png": "Best parameters (Fig. 7b)",
    "scatter.png": "Estimates (Fig. 7c)", "fit.png": "Recorded and fitted force", "tissue.png":
    "Identification on tissues (Fig. 14)", "positioning.png": "Positioning experiment (Fig. 16)",
    "depth.png": "Depth experiment (Fig. 17)", "velocity_coarse.png": "Coarse velocity sweep (Fig. 10)",
    "velocity_fine.png": "Fine sweep, fit and optimum (Fig. 11)",
    "velocity_surface.png": "Depth-velocity surface (Fig. 12)", "landscape.png": "Fitness landscape",
}

MAX_RESULT_BYTES = 256 * inputs.MIB
"""Largest result file read (a paper-scale run's result.json holds a few MiB)."""

MAX_DEPTH = 64
"""Deepest nesting of objects and lists a result file may hold (a result's own is under 10)."""

_TYPES = {"an object": dict, "a list": list, "text": str, "a number": numbers.Real, "true or false": bool,
          "a number or a list": (numbers.Real, list)}

FIELDS = {
    "command": "text", "created": "text", "device": "text", "versions": "an object", "warnings": "a list",
    "warnings.*": "text", "modes": "a list", "modes.*": "text", "stop_reason": "a list", "stop_reason.*": "text",
    "parameters": "an object", "parameters.*.identifiable": "true or false", "fit": "an object",
    "errors_percent": "an object", "stop_reasons": "an object", "polish": "an object", "repeats": "a list",
    "k_summary_N_per_mm": "an object", "c_summary_Ns_per_mm": "an object", "k_error_percent": "a number or a list",
    "c_error_percent": "a number or a list", "paper": "an object", "searches_velocity_mm_s": "a list",
    "surface": "an object", "surface.optimal_velocity_mm_s": "a list", "surface.depth_mm": "a list",
    "positioning": "an object", "positioning.*_coincidence": "a number", "positioning.patients": "a list",
    "positioning.direct_mm": "a list", "positioning.compensated_mm": "a list",
    "positioning.patient_deviation_mm": "a list", "depth": "an object", "depth.depth_mm": "a list",
    "depth.*_mean_mm": "a list", "depth.patients": "a list",
}
"""What the fields a headline reads must be, by dotted path (``*``: any text, dots too); a list's elements are
``LIST.*``. JSON null (a NaN) is allowed everywhere: a headline shows it as missing."""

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
.key { color: #888; font-family: ui-monospace, monospace; font-size: 0.8em; margin-left: 0.5em; white-space: nowrap; }
th .key { display: block; margin-left: 0; font-weight: normal; }
table.answer { font-size: 1.05em; } table.answer td:first-child { font-weight: 600; }
table.answer td:nth-child(4), table.answer th:nth-child(4) { white-space: nowrap; }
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


def _stem(key: str) -> str:
    """The key without its unit suffix."""
    for suffix, _ in UNITS:
        if key.endswith(suffix) and len(key) > len(suffix):
            return key[: -len(suffix)]
    return key


def name(key: str) -> str:
    """A readable name of a key: 'k_std_N_per_mm' -> 'k standard deviation', 'wall_s' -> 'wall time'."""
    stem = _stem(key)
    if key in NAMES or stem in NAMES:
        return NAMES.get(key, NAMES.get(stem))
    words = stem.replace("_config", " configuration").split("_")
    return " ".join(NAMES.get(w, w) if w in ("std", "rms", "r2", "ci95") else w for w in words)


def title(key: str) -> str:
    """A section heading from a key: 'positioning_config' -> 'Positioning configuration'."""
    text = name(key)
    return text[:1].upper() + text[1:]


def _path_unit(path: str) -> str:
    """The unit of a dotted key: the outermost part that names one (``k_summary_N_per_mm.mean`` is in N/mm,
    ``errors_percent.k_N_per_mm`` in %)."""
    for part in path.split("."):
        if unit(part):
            return unit(part)
    return ""


def _numeric(value) -> bool:
    number = lambda v: isinstance(v, numbers.Real) and not isinstance(v, bool)
    return number(value) or (isinstance(value, list) and bool(value) and all(number(v) or v is None for v in value))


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


def _keyed_records(value) -> bool:
    """An object of objects of plain values that share most of their keys (one table row each: per parameter)."""
    if not isinstance(value, dict) or len(value) < 2 or not all(isinstance(v, dict) and v for v in value.values()):
        return False
    if not all(_plain(x) or _inline(x) for v in value.values() for x in v.values()):
        return False
    keys = [set(v) for v in value.values()]
    return 2 * len(set.intersection(*keys)) >= len(set.union(*keys))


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
    records = [(k, v) for k, v in obj.items() if _records(v) or _keyed_records(v)]
    subs = [(k, v) for k, v in obj.items() if isinstance(v, dict) and v and not _keyed_records(v)]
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


def _heading(text, level) -> str:
    level = min(level, 6)
    return f"<h{level}>{_e(text)}</h{level}>"


def _section(heading, obj: dict, level: int) -> list:
    """A heading and an object's tables; sub-objects without tables are flattened into its key table."""
    rows, series, records, subs = _layout(obj)
    nested = [(k, v) for k, v in subs if _tabular(v)]
    rows += [(f"{k}.{path}", value) for k, v in subs if not _tabular(v) for path, value in _flatten(v)]
    parts = [_heading(heading, level)]
    if rows:
        parts.append(_key_table(rows))
    parts += [_series_table(obj, keys[i:i + MAX_COLUMNS]) for keys in series
              for i in range(0, len(keys), MAX_COLUMNS)]
    for key, value in records:
        table = _record_table(value) if isinstance(value, list) else _keyed_table(key, value)
        parts += [_heading(f"{heading}: {title(key)}", level + 1), table]
    for key, value in nested:
        parts += _section(f"{heading}: {title(key)}", value, level + 1)
    return parts


def _named(key) -> str:
    """A readable name with the JSON key beside it."""
    readable = ".".join(name(part) for part in key.split("."))
    return f"{_e(readable)}<span class='key'>{_e(key)}</span>" if readable != key else _e(key)


def _header(key) -> str:
    readable = name(key) + (f" ({unit(key)})" if unit(key) else "")
    return f"<th>{_e(readable)}" + (f"<span class='key'>{_e(key)}</span>" if name(key) != key else "") + "</th>"


def _key_table(pairs) -> str:
    rows = "".join(f"<tr><td>{_named(k)}</td>{_cell(v)}<td>{_e(_path_unit(k) if _numeric(v) else '')}</td></tr>"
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


def _keyed_table(key, records: dict) -> str:
    """One row per entry (a parameter), its unit from the entry's name (or the object's)."""
    columns = list(dict.fromkeys(k for r in records.values() for k in r))
    rows = "".join(f"<tr><td>{_named(entry)}</td>" + "".join(_cell(r.get(c)) for c in columns)
                   + f"<td>{_e(unit(entry) or unit(key))}</td></tr>" for entry, r in records.items())
    return (f"<table><tr><th>{_e(name(key))}</th>{''.join(_header(c) for c in columns)}<th>unit</th></tr>"
            f"{rows}</table>")


def _figure(path: Path) -> str:
    """A PNG embedded as base64; a wide one (from its header's width and height) gets the full width."""
    raw = inputs.read_bytes(path, "figure", MAX_RESULT_BYTES)
    width, height = int.from_bytes(raw[16:20], "big"), int.from_bytes(raw[20:24], "big")
    wide = ' class="wide"' if raw[12:16] == b"IHDR" and width > 1.8 * max(height, 1) else ""
    data = base64.b64encode(raw).decode("ascii")
    caption = f"{FIGURES[path.name]} · {path.name}" if path.name in FIGURES else path.name
    return (f'<figure{wide}><img alt="{_e(path.stem)}" src="data:image/png;base64,{data}">'
            f"<figcaption>{_e(caption)}</figcaption></figure>")


def _number(value, digits=4) -> str:
    return "—" if not isinstance(value, numbers.Real) or isinstance(value, bool) else f"{value:.{digits}g}"


def _interval(pair, digits=4) -> str:
    ok = isinstance(pair, list) and len(pair) == 2 and all(isinstance(v, numbers.Real) for v in pair)
    return f"[{_number(pair[0], digits)}, {_number(pair[1], digits)}]" if ok else ""


def _digits(value, pair, least=4) -> int:
    """Significant digits that tell a value's interval ends apart: two digits of its width."""
    if not (isinstance(value, numbers.Real) and isinstance(pair, list) and len(pair) == 2
            and all(isinstance(v, numbers.Real) for v in pair) and pair[1] > pair[0] and value):
        return least
    return max(least, min(12, int(math.ceil(math.log10(abs(value) / (pair[1] - pair[0])))) + 2))


def _identify_headline(r) -> list:
    rows = []
    for key, entry in (r.get("parameters") or {}).items():
        if isinstance(entry, dict) and entry.get("free"):
            note = {True: "determined", False: f"not determined: {entry.get('why', '')}"}.get(entry.get("identifiable"),
                                                                                             "")
            digits = _digits(entry.get("value"), entry.get("ci95"))
            rows.append((name(key), _number(entry.get("value"), digits), _interval(entry.get("ci95"), digits),
                         unit(key), note))
    if not rows:  # an older result: the legacy means
        rows = [(name(key), _number(r.get(key)), _interval(r.get(key.replace("_N", "_ci95_N"))), unit(key), "")
                for key in ("k_N_per_mm", "c_Ns_per_mm") if key in r]
    fit = r.get("fit") or {}
    for key in ("force_r2", "force_rms_N", "deformation_r2", "deformation_rms_mm"):
        if key in fit:
            rows.append((f"fit: {name(key)}", _number(fit[key]), "", unit(key), ""))
    if isinstance(r.get("fitness_over_noise_floor"), numbers.Real):
        rows.append(("best fitness / noise floor", _number(r["fitness_over_noise_floor"], 3), "", "",
                     "near 1: the twin explains the recording"))
    for key, value in (r.get("errors_percent") or {}).items():
        rows.append((f"error of {name(key)} against the twin's truth", _number(value, 3), "", "%", ""))
    stops = ", ".join(f"{v} {k}" for k, v in (r.get("stop_reasons") or {}).items())
    polish = r.get("polish") or {}
    time_note = f"+ polish {_number(polish.get('wall_s'), 3)} s" if polish else ""
    rows += _recording_rows(r)
    rows.append(("swarms", str(len(r.get("repeats") or [])), "", "", f"stopped by {stops}" if stops else ""))
    rows.append(("wall time", _number(r.get("wall_s"), 3), "", "s", time_note))
    return rows


def _recording_rows(r) -> list:
    """A joint fit's recordings (each one's own parameters and force R²) and the held-out predictions."""
    rows = []
    for rec in r.get("recordings") or []:
        label = rec.get("recording") or rec.get("file")
        for key, entry in (rec.get("parameters") or {}).items():
            digits = _digits(entry.get("value"), entry.get("ci95"))
            rows.append((f"{label}: {name(key)}", _number(entry.get("value"), digits),
                         _interval(entry.get("ci95"), digits), unit(key), ""))
        rows.append((f"{label}: fit: {name('force_r2')}", _number((rec.get("fit") or {}).get("force_r2")), "", "", ""))
    for v in r.get("validation") or []:
        rows.append((f"predicted {str(v.get('file')).rsplit('/', 1)[-1]}: {name('force_r2')}", _number(v.get("force_r2")), "", "",
                     f"RMS {_number(v.get('force_rms_N'), 3)} N, its offsets re-fitted"))
    return rows


def _tissue_headline(r) -> list:
    rows = [("tissue preset", str(r.get("tissue")), "", "", f"{r.get('trials')} trials, each its own drawn truth")]
    for key in ("k_N_per_mm", "c_Ns_per_mm"):
        s = r.get(key.replace("_N", "_summary_N")) or {}
        given = r.get(key.split("_")[0] + "_error_percent")
        errors = [abs(v) for v in given if isinstance(v, numbers.Real)] if isinstance(given, list) else []
        note = f"mean |error| against each trial's truth {sum(errors) / len(errors):.2g} %" if errors else ""
        rows.append((f"{name(key)}, mean (min–max)", _number(s.get("mean")),
                     _interval([s.get("min"), s.get("max")]), unit(key), note))
    reasons = r.get("stop_reason") or []
    stops = ", ".join(f"{reasons.count(x)} {x}" for x in dict.fromkeys(reasons))
    rows.append(("wall time", _number(r.get("wall_s"), 3), "", "s", f"stopped by {stops}" if stops else ""))
    return rows


MODE_NAMES = {"direct": ("direct", "direct_mm"), "nominal": ("compensated", "compensated_mm"),
              "patient": ("patient", "patient_deviation_mm")}
"""A compensation result's keys of each mode: (prefix of its ``*_coincidence``, ``*_mean_mm``, ... keys, the key of
its |deviation| per puncture); ``nominal`` keeps the ``compensated_*`` keys of before patient mode."""


def _compensate_headline(r) -> list:
    rows, modes = [], [m for m in r.get("modes") or [] if m in MODE_NAMES]
    p = r.get("positioning")
    if isinstance(p, dict):
        share = lambda m: p.get(f"{MODE_NAMES[m][0]}_coincidence")  # a number or null (checked at load)
        rates = " → ".join(f"{m} {100 * share(m):.0f} %" if share(m) is not None else f"{m} — %" for m in modes)
        rows.append((f"positioning at {_number(p.get('depth_mm'))} mm: coincidence (|deviation| < "
                     f"{_number(p.get('threshold_mm'))} mm)", rates, "", "", ""))
        for m in modes:
            values = [v for v in p.get(MODE_NAMES[m][1]) or [] if isinstance(v, numbers.Real)]
            if values:
                rows.append((f"positioning: |deviation|, {m}, mean (min–max)", _number(sum(values) / len(values), 3),
                             _interval([min(values), max(values)], 3), "mm", f"n={len(values)}"))
    d = r.get("depth")
    if isinstance(d, dict):
        depths = d.get("depth_mm") or []
        for m in modes:
            means = [v for v in d.get(f"{MODE_NAMES[m][0]}_mean_mm") or [] if isinstance(v, numbers.Real)]
            if means and depths:
                rows.append((f"depth {_number(depths[0])}–{_number(depths[-1])} mm: mean |deviation|, {m}",
                             f"{_number(means[0], 3)} → {_number(means[-1], 3)}",
                             _interval([min(means), max(means)], 3), "mm", "shallowest → deepest; [min, max]"))
    for name, e in (("positioning", p), ("depth", d)):
        plans = [x for x in (e.get("patients") or [] if isinstance(e, dict) else []) if isinstance(x, dict)]
        speeds = [x.get("correction_velocity_mm_s") for x in plans]
        speeds = [v for v in speeds if isinstance(v, numbers.Real)]
        if speeds:
            unsafe = sum(isinstance(x.get("plan"), dict) and not x["plan"].get("safe") for x in plans)
            rows.append((f"{name}: planned correction velocity per patient", "", _interval([min(speeds), max(speeds)]),
                         "mm/s", f"{len(speeds)} identifications; {unsafe} without a velocity predicted safe"))
    rows.append(("wall time", _number(r.get("wall_s"), 3), "", "s", ""))
    return rows


def _velocity_headline(r) -> list:
    paper = r.get("paper") or {}
    fit = r.get("fit") or {}
    std = r.get("optimal_velocity_std_mm_s")
    spread = f"SD {std:.3f} mm/s over {len(r.get('searches_velocity_mm_s') or [])} searches; " \
        if isinstance(std, numbers.Real) else ""
    rows = [("optimal velocity", _number(r.get("optimal_velocity_mm_s"), 5), "", "mm/s",
             f"{spread}paper {_interval(paper.get('optimal_velocity_mm_s'))}"),
            ("axial deviation at it", _number(r.get("optimal_deviation_mm")), "", "mm", ""),
            (f"fit R² (degree {fit.get('degree')})", _number(fit.get("r2")), "", "",
             f"paper {_number(paper.get('r2'))}")]
    surface = r.get("surface")
    if isinstance(surface, dict) and surface.get("optimal_velocity_mm_s"):
        v = [x for x in surface["optimal_velocity_mm_s"] if isinstance(x, numbers.Real)] or [math.nan]
        depth = surface.get("depth_mm") or [0]
        rows.append((f"optimal velocity over {_number(depth[0])}–{_number(depth[-1])} mm", "",
                     _interval([min(v), max(v)]), "mm/s", "range over the depths"))
    rows.append(("wall time", _number(r.get("wall_s"), 3), "", "s", ""))
    return rows


def _landscape_headline(r) -> list:
    return [("grid minimum: k", _number(r.get("min_k_N_per_mm")), "", "N/mm", ""),
            ("grid minimum: c", _number(r.get("min_c_Ns_per_mm")), "", "N·s/mm", ""),
            ("grid minimum: fitness J", _number(r.get("min_fitness")), "", "",
             f"{r.get('grid_k')} × {r.get('grid_c')} grid")]


def headline(result: dict) -> list:
    """The answer of a result: (quantity, value, interval, unit, note) rows for its command."""
    command = result.get("command") or ""
    if command == "identify --tissue" or ("tissue" in result and "k_summary_N_per_mm" in result):
        return _tissue_headline(result)
    if command == "compensate" or "positioning" in result or "depth" in result:
        return _compensate_headline(result)
    if command == "velocity" or "optimal_velocity_mm_s" in result:
        return _velocity_headline(result)
    if command == "landscape" or "min_fitness" in result:
        return _landscape_headline(result)
    if command == "identify" or "repeats" in result:
        return _identify_headline(result)
    return []


def _answer(rows) -> str:
    number = lambda v: v.replace(".", "", 1).replace("-", "", 1).replace("e", "", 1).isdigit()
    cells = lambda row: "".join(f'<td class="num">{_e(v)}</td>' if i == 1 and number(v) else f"<td>{_e(v)}</td>"
                                for i, v in enumerate(row))
    return ("<table class='answer'><tr><th>quantity</th><th>value</th><th>95 % interval or range</th>"
            "<th>unit</th><th>note</th></tr>" + "".join(f"<tr>{cells(r)}</tr>" for r in rows) + "</table>")


def read_json(path, missing: str, what: str = "result file"):
    """The value a JSON file holds; a missing file is the InputError ``missing``, an unreadable one (not a
    regular file, over :data:`MAX_RESULT_BYTES`, nested over :data:`MAX_DEPTH`) an InputError naming it
    ``what`` and its path."""
    path = Path(path)
    label = f"{what} {path}"
    try:
        value = json.loads(inputs.read_bytes(path, what, MAX_RESULT_BYTES).decode("utf-8"))
    except FileNotFoundError:
        raise InputError(missing) from None
    except RecursionError:
        raise InputError(f"cannot read {label}: nested more than {MAX_DEPTH} deep") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise InputError(f"cannot read {label}: {e}") from None
    if _depth(value) > MAX_DEPTH:
        raise InputError(f"cannot read {label}: nested more than {MAX_DEPTH} deep")
    return value


def _depth(value) -> int:
    """How deep objects and lists nest in a JSON value (a scalar: 0), found without recursion."""
    deepest, level = 0, [(value, 1)]
    while level:
        item, depth = level.pop()
        children = item.values() if isinstance(item, dict) else item if isinstance(item, list) else None
        if children is not None:
            deepest = max(deepest, depth)
            if depth <= MAX_DEPTH:
                level.extend((child, depth + 1) for child in children)
    return deepest


def load(result_dir) -> dict:
    """The result directory's ``result.json``; any problem is an :class:`InputError`."""
    directory = Path(result_dir)
    if not directory.is_dir():
        raise InputError(f"result directory not found: {directory}")
    path = directory / "result.json"
    result = read_json(path, f"{directory} has no result.json (is it a result directory?)")
    if not isinstance(result, dict):
        raise InputError(f"{path} must hold a JSON object")
    _check_fields(result, path)
    return result


def _check_fields(result: dict, path):
    """Refuse a result whose headline fields (:data:`FIELDS`) have other types: one line naming the first."""
    level = [(key, value) for key, value in result.items()]
    while level:
        key, value = level.pop(0)
        want = next((kind for pattern, kind in FIELDS.items() if fnmatch.fnmatchcase(key, pattern)), None)
        is_bool = isinstance(value, bool)
        if want and value is not None and (not isinstance(value, _TYPES[want]) or is_bool != (want == "true or false")):
            raise InputError(f"{path}: {key} must be {want}, not {json.dumps(value)[:40]}")
        if key.count(".") < 2 and isinstance(value, (dict, list)):
            items = value.items() if isinstance(value, dict) else enumerate(value)
            level.extend((f"{key}.{child}", v) for child, v in items if want == "a list" or isinstance(value, dict))


def render(result_dir) -> str:
    """The HTML report of a result directory."""
    directory = Path(result_dir)
    result = load(directory)
    command = result.get("command") if isinstance(result.get("command"), str) else None
    heading = f"axial-jax {command}" if command else "axial-jax result"
    versions = result.get("versions") if isinstance(result.get("versions"), dict) else {}
    warnings = result.get("warnings") if isinstance(result.get("warnings"), list) else []
    figures = sorted(p for p in directory.glob("*.png") if p.is_file())  # not a directory named *.png
    files = sorted(p for p in directory.iterdir()
                   if p.is_file() and p.suffix != ".html" and not p.name.startswith("."))
    config = {k: v for k, v in result.items() if k in CONFIGURATION or k.endswith("_config")}
    top = {k: v for k, v in result.items() if k not in config and k not in META}
    created, commit = result.get("created"), versions.get("commit")
    meta = [f"result directory <code>{_e(directory.resolve())}</code>"]
    meta += [f"run {_e(created)}"] if created else []
    meta += [f"commit <code>{_e(str(commit)[:12])}</code>"] if commit else []
    meta += [f"axial_jax {_e(versions['axial_jax'])}"] if versions.get("axial_jax") else []
    meta += [f"device {_e(result['device'])}"] if isinstance(result.get("device"), str) else []
    meta.append("units mm, s, N")

    parts = [
        "<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
        f"<title>{_e(heading)}: {_e(directory.resolve().name)}</title><style>{STYLE}</style></head><body>",
        f"<h1>{_e(heading)}: {_e(directory.resolve().name)}</h1>",
        f'<p class="meta">{" · ".join(meta)}</p>',
    ]
    answer = headline(result)
    if answer:
        parts += ["<h2>Answer</h2>", _answer(answer)]
    if warnings:
        parts.append('<div class="warn"><b>Warnings</b><ul>'
                     + "".join(f"<li>{_e(w)}</li>" for w in warnings) + "</ul></div>")
    if figures:
        parts += ["<h2>Figures</h2>", "<div>" + "".join(_figure(p) for p in figures) + "</div>"]
    parts += _section("Results", top, 2)
    if config:
        parts += _section("Configuration", config, 2)
    run = {"command": command, "created": created, **versions}
    parts += ["<h2>Run and versions</h2>", "<table>" + "".join(
        f"<tr><th>{_e(k)}</th><td>{_e(_format(v))}</td></tr>" for k, v in run.items() if v is not None) + "</table>"]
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
