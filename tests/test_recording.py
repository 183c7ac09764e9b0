"""Rig recordings: every format feature round-trips, every bad file and absurd recording is refused."""

import argparse

import numpy as np
import pytest

from axial_jax.cli import formats
from axial_jax.cli.flags import shared
from axial_jax.data.recording import MAX_FORCE_N, MAX_SIMULATED_S, Format, check_plausible, read
from axial_jax.data.reference import Reference, read_csv
from axial_jax.errors import InputError


def puncture(rate_hz=1000.0, seconds=2.0, velocity=10.0, noise=0.01, seed=0):
    """A plausible recording: the needle at constant speed, a force that stiffens, sensor noise."""
    t = np.arange(int(rate_hz * seconds)) / rate_hz
    x = velocity * t
    force = 0.004 * x ** 2 + np.random.default_rng(seed).normal(0.0, noise, t.size)
    return Reference(t, x, force)


def write(tmp_path, text, name="rec.csv", encoding="utf-8"):
    path = tmp_path / name
    path.write_bytes(text.encode(encoding) if isinstance(text, str) else text)
    return path


def table(*columns, fmt="{:.9g}", sep=","):
    return "".join(sep.join(fmt.format(v) for v in row) + "\n" for row in zip(*columns))


def refused(path, fmt=Format()):
    with pytest.raises(InputError) as e:
        read(path, fmt)
    message = str(e.value)
    assert "\n" not in message and str(path) in message
    return message


# --- round trips -------------------------------------------------------------------------------------------

def test_default_format_reads_what_read_csv_reads(tmp_path):
    ref = Reference(np.linspace(0, 1, 50), np.linspace(0, 12, 50), np.linspace(0, 3, 50) ** 2,
                    deformation_mm=np.linspace(0, 2, 50), theta_deg=np.linspace(0, 90, 50),
                    target_mm=np.linspace(0, 0.5, 50))
    path = tmp_path / "ref.csv"
    path.write_text(ref.to_csv())
    ours, theirs = read(path), read_csv(path)
    assert ours.columns == theirs.columns == ref.columns
    for name in ref.columns:
        np.testing.assert_array_equal(getattr(ours, name), getattr(theirs, name))


def test_default_format_reads_read_csv_oddities(tmp_path):
    """Quoted numbers, spaces around fields and a text column we do not use, as read_csv allows."""
    path = write(tmp_path, 'note, force_N ,t_s,x_mm\nstart,"0.5", 0 ,1\n"a, b",0.75,0.1, 2.5 \n')
    ours, theirs = read(path), read_csv(path)
    for name in ("t_s", "x_mm", "force_N"):
        np.testing.assert_array_equal(getattr(ours, name), getattr(theirs, name))
    np.testing.assert_array_equal(ours.force_N, [0.5, 0.75])


def test_headerless_file_in_metres(tmp_path):
    ref = puncture()
    path = write(tmp_path, table(ref.t_s, ref.x_mm / 1e3, ref.force_N))
    got = read(path, Format(x_unit="m"))
    np.testing.assert_allclose(got.x_mm, ref.x_mm, rtol=1e-8, atol=1e-9)
    np.testing.assert_allclose(got.force_N, ref.force_N, rtol=1e-8)
    assert read(path, Format(header=False, x_unit="m")).columns == ("t_s", "x_mm", "force_N")


def test_headerless_indices_and_units(tmp_path):
    path = write(tmp_path, "5,0.0,0,0\n6,0.1,2000,1000\n7,0.2,4000,3000\n")
    got = read(path, Format(columns={"force_N": 0, "t_s": 1, "x_mm": 2, "deformation_mm": 3},
                            x_unit="um", deformation_unit="um", header=False))
    np.testing.assert_allclose(got.x_mm, [0, 2, 4])
    np.testing.assert_allclose(got.deformation_mm, [0, 1, 3])
    np.testing.assert_array_equal(got.force_N, [5, 6, 7])
    extra = read(path, Format(columns={"theta_deg": 3}))
    np.testing.assert_array_equal(extra.theta_deg, [0, 1000, 3000])
    np.testing.assert_array_equal(extra.force_N, [0, 2000, 4000])


def test_renamed_columns_keep_the_rest_by_name(tmp_path):
    path = write(tmp_path, "fz,time,theta_deg,pos,x_mm\n1,0,10,0,99\n2,0.5,20,3,98\n")
    got = read(path, Format(columns={"t_s": "time", "x_mm": "pos", "force_N": "fz"}))
    np.testing.assert_array_equal(got.x_mm, [0, 3])
    np.testing.assert_array_equal(got.theta_deg, [10, 20])
    np.testing.assert_array_equal(got.force_N, [1, 2])


def test_bom_crlf_spaces_comments_and_trailing_blanks(tmp_path):
    text = ("\r\n# rig 3, 2024\r\nt_s , x_mm, force_N\r\n 0 , 0 , 0.1 \r\n# pause\r\n"
            "0.5,5,0.4  # noted\r\n1,10, 0.9\r\n\r\n  \r\n\t\r\n")
    got = read(write(tmp_path, "\ufeff" + text))
    np.testing.assert_array_equal(got.t_s, [0, 0.5, 1])
    np.testing.assert_array_equal(got.force_N, [0.1, 0.4, 0.9])


def test_time_in_ms_and_negative_force_sign(tmp_path):
    path = write(tmp_path, "t_s,x_mm,force_N\n0,0,-0.1\n500,5,-0.4\n1000,10,-0.9\n")
    got = read(path, Format(time_unit="ms", force_sign=-1))
    np.testing.assert_allclose(got.t_s, [0, 0.5, 1])
    np.testing.assert_array_equal(got.force_N, [0.1, 0.4, 0.9])


def test_positions_that_count_down_and_a_force_in_millinewtons(tmp_path):
    """The feed axis's sign turns x, the target and the deformation alike; the force's unit scales it to N."""
    path = write(tmp_path, "t_s,x_mm,force_N,deformation_mm,target_mm\n0,0,100,0,-30\n1,-5,400,-0.5,-30.5\n")
    got = read(path, Format(x_sign=-1, force_unit="mN", force_sign=-1))
    np.testing.assert_array_equal(got.x_mm, [0, 5])
    np.testing.assert_array_equal(got.deformation_mm, [0, 0.5])
    np.testing.assert_array_equal(got.target_mm, [30, 30.5])
    np.testing.assert_allclose(got.force_N, [-0.1, -0.4])
    backwards = read(write(tmp_path, "x_mm,force_N\n-2,0\n-5,0.2\n", "v.csv"), Format(velocity_mm_s=3.0, x_sign=-1))
    np.testing.assert_allclose(backwards.t_s, [0, 1])


def test_force_against_displacement_with_velocity(tmp_path):
    path = write(tmp_path, "x_mm,force_N\n2,0\n5,0.2\n11,1.4\n")
    got = read(path, Format(velocity_mm_s=3.0))
    np.testing.assert_allclose(got.t_s, [0, 1, 3])
    np.testing.assert_array_equal(got.x_mm, [2, 5, 11])
    headerless = read(write(tmp_path, "0.002,0\n0.005,0.2\n0.011,1.4\n", "h.csv"),
                      Format(velocity_mm_s=3.0, x_unit="m"))
    np.testing.assert_allclose(headerless.t_s, [0, 1, 3])


def test_a_digitised_vertical_drop_reads_and_weighs_nothing_of_its_own(tmp_path):
    """Points of one x (a drop traced as a vertical line, a quantised encoder) share one instant: they are read,
    and only the half-spans to the drop's neighbours count in the objective, however many points trace it."""
    drop = "".join(f"4,{f:g}\n" for f in np.linspace(1.0, 0.2, 21))
    path = write(tmp_path, "x_mm,force_N\n0,0\n2,0.5\n" + drop + "6,0.3\n8,0.4\n")
    got = read(path, Format(velocity_mm_s=2.0))
    np.testing.assert_allclose(got.t_s, [0, 1] + [2] * 21 + [3, 4])
    w = got.sample_weights_s()
    np.testing.assert_allclose(w, [1, 1, 0.5] + [0] * 19 + [0.5, 1, 1])
    signals = got.signals(0.5)
    assert signals.weight.sum() == pytest.approx(5.0)  # the recording's 4 s and a half interval at each end
    assert signals.force[4] == pytest.approx(0.6)  # the drop's step: its top and bottom, half each
    assert got.samples_per_step(0.5)[4] == pytest.approx(2.0)


def test_a_curve_digitised_in_any_order_reads_sorted_by_x(tmp_path):
    """``sort_x`` puts a digitised curve's points (traced in two passes, a drop top to bottom) in order of x; without
    it the backward step is refused, naming the flag; it needs a velocity."""
    path = write(tmp_path, "x_mm,force_N\n0,0\n4,1.0\n4,0.6\n4,0.2\n8,0.4\n2,0.5\n6,0.3\n")
    assert "--sort-x" in refused(path, Format(velocity_mm_s=2.0))
    got = read(path, Format(velocity_mm_s=2.0, sort_x=True))
    np.testing.assert_array_equal(got.x_mm, [0, 2, 4, 4, 4, 6, 8])
    np.testing.assert_array_equal(got.force_N, [0, 0.5, 1.0, 0.6, 0.2, 0.3, 0.4])
    with pytest.raises(InputError, match="give its velocity too"):
        Format(sort_x=True)


def test_irregular_sampling_weighs_time_not_samples():
    """A stretch sampled ten times as densely counts for the same time as a sparse one of equal length."""
    t = np.r_[np.arange(0, 1, 0.01), np.arange(1, 2.001, 0.1)]
    ref = Reference(t, 5 * t, np.where(t < 1, 1.0, 3.0))
    signals = ref.signals(0.001)
    dense, sparse = signals.weight[signals.t < 0.995].sum(), signals.weight[signals.t > 1.005].sum()
    assert dense == pytest.approx(1.0, abs=1e-9) and sparse == pytest.approx(1.0, abs=1e-9)
    assert np.sum(signals.weight * signals.force) / signals.weight.sum() == pytest.approx(2.0, abs=0.05)


def test_a_simulation_is_read_at_each_samples_nearest_step_where_the_objective_compares_it():
    """A sample 0.4 ms after a step at which the simulated force drops reads that step's value, as the objective
    (:meth:`Reference.signals`) compares it, not 40 % of the drop."""
    t = np.array([0.0, 0.0014, 0.0026, 0.0031])
    ref = Reference(t, 5 * t, np.ones(4))
    simulated = np.array([[2.0, 2.0, 0.5, 0.5], [0.0, 1.0, 2.0, 3.0]])
    np.testing.assert_array_equal(ref.at_samples(simulated, 0.001), [[2.0, 2.0, 0.5, 0.5], [0.0, 1.0, 3.0, 3.0]])
    np.testing.assert_array_equal(ref.signals(0.001).weight > 0, [True, True, False, True])


@pytest.mark.parametrize("delimiter, sep", [(";", ";"), ("\t", "\t"), ("whitespace", "  "), ("auto", ";"),
                                            ("auto", "\t"), ("auto", " "), ("auto", ",")])
def test_delimiters(tmp_path, delimiter, sep):
    header = sep.join(("t_s", "x_mm", "force_N")) + "\n"
    path = write(tmp_path, header + table([0, 1], [0, 5], [0.1, 2], sep=sep))
    np.testing.assert_array_equal(read(path, Format(delimiter=delimiter)).x_mm, [0, 5])


@pytest.mark.parametrize("rate_hz", [100.0, 10_000.0])
def test_sample_rates_100_hz_to_10_khz(tmp_path, rate_hz):
    ref = puncture(rate_hz=rate_hz)
    path = tmp_path / "ref.csv"
    path.write_text(ref.to_csv())
    got = read(path)
    np.testing.assert_allclose(got.force_N, ref.force_N, rtol=1e-8, atol=1e-12)
    assert check_plausible(got) == []


# --- format and file errors --------------------------------------------------------------------------------

@pytest.mark.parametrize("kwargs, words", [
    ({"columns": {"time": "t"}}, "unknown column name 'time'"),
    ({"columns": {"t_s": ""}}, "column t_s must be"),
    ({"columns": {"t_s": -1}}, "column t_s must be"),
    ({"columns": {"t_s": True}}, "column t_s must be"),
    ({"columns": {"t_s": "a", "x_mm": "a"}}, "two names"),
    ({"columns": ["t_s"]}, "columns must map"),
    ({"header": "yes"}, "header must be"),
    ({"header": False, "columns": {"t_s": "time"}}, "0-based indices"),
    ({"x_unit": "cm"}, "x_unit must be one of"),
    ({"deformation_unit": "in"}, "deformation_unit must be one of"),
    ({"time_unit": "min"}, "time_unit must be one of"),
    ({"delimiter": "|"}, "delimiter must be one of"),
    ({"force_sign": 2}, "force_sign must be 1 or -1"),
    ({"force_sign": True}, "force_sign must be 1 or -1"),
    ({"x_sign": 0}, "x_sign must be 1 or -1"),
    ({"x_sign": False}, "x_sign must be 1 or -1"),
    ({"force_unit": "kN"}, "force_unit must be one of"),
    ({"velocity_mm_s": 0.0}, "velocity must be a positive"),
    ({"velocity_mm_s": float("nan")}, "velocity must be a positive"),
    ({"velocity_mm_s": 3.0, "columns": {"t_s": "time"}}, "ambiguous"),
    ({"velocity_mm_s": 3.0, "time_unit": "ms"}, "no time column"),
])
def test_format_refuses_bad_settings(kwargs, words):
    with pytest.raises(InputError, match=words):
        Format(**kwargs)


def test_format_is_immutable():
    fmt = Format(columns={"t_s": "time"})
    with pytest.raises(TypeError):
        fmt.columns["x_mm"] = "pos"


def test_missing_unreadable_and_not_utf8_files(tmp_path):
    assert "not found" in refused(tmp_path / "absent.csv")
    assert "is a directory, not a regular file" in refused(tmp_path)
    latin = write(tmp_path, "t_s,x_mm,force_N\n0,0,0\n# caf\xe9\n1,1,1\n", encoding="latin-1")
    assert "not UTF-8" in refused(latin) and "line 3" in refused(latin)


@pytest.mark.parametrize("text, words", [
    ("", "is empty"),
    ("\n  \n# only a comment\n", "is empty"),
    ("t_s,x_mm,force_N\n", "0 data row(s)"),
    ("t_s,x_mm,force_N\n0,0,0\n", "1 data row(s)"),
])
def test_empty_files(tmp_path, text, words):
    assert words in refused(write(tmp_path, text))


def test_a_column_the_file_lacks_shows_its_header(tmp_path):
    path = write(tmp_path, "time,pos,fz\n0,0,0\n1,1,1\n")
    message = refused(path, Format(columns={"t_s": "time", "x_mm": "position", "force_N": "fz"}))
    assert "no column 'position' for x_mm" in message and "header: time,pos,fz" in message
    assert "no column 'x_mm'" in refused(path, Format(columns={"t_s": "time", "force_N": "fz"}))
    assert "no column index 7" in refused(path, Format(columns={"t_s": 0, "x_mm": 7, "force_N": 2}))
    twice = Format(columns={"t_s": "time", "x_mm": "pos", "force_N": 0})
    assert "t_s and force_N both map to field 1" in refused(path, twice)
    headerless = write(tmp_path, "0,0,0\n1,1,1\n", "h.csv")
    named = Format(columns={"t_s": "time", "x_mm": 1, "force_N": 2})
    assert "give column t_s as a 0-based index" in refused(headerless, named)


def test_a_non_number_names_line_and_field(tmp_path):
    path = write(tmp_path, "t_s,x_mm,force_N\n0,0,0\n\n# note\n1,1,1\n2,2,high\n")
    assert "line 6, field 3 (force_N): 'high' is not a number" in refused(path)
    blank = write(tmp_path, "t_s,x_mm,force_N\n0,0,0\n1,,1\n", "blank.csv")
    assert "line 3, field 2 (x_mm): '' is not a number" in refused(blank)
    underscore = write(tmp_path, "t_s,x_mm,force_N\n0,0,0\n1,1_0,1\n", "u.csv")
    assert "'1_0' is not a number" in refused(underscore)


def test_ragged_rows(tmp_path):
    path = write(tmp_path, "t_s,x_mm,force_N\n0,0,0\n1,1\n")
    assert "line 3 has 2 fields, too few for force_N (field 3): ragged rows" in refused(path)


def test_non_finite_and_non_increasing_times(tmp_path):
    assert "line 3: x_mm has a non-finite value" in refused(write(tmp_path, "t_s,x_mm,force_N\n0,0,0\n1,nan,1\n"))
    path = write(tmp_path, "t_s,x_mm,force_N\n0,0,0\n1,1,1\n# c\n0.5,2,2\n", "t.csv")
    assert "line 5: time t_s decreases at sample 3" in refused(path)


def test_time_from_a_column_or_a_velocity_never_both_nor_neither(tmp_path):
    no_time = write(tmp_path, "x_mm,force_N\n0,0\n1,1\n")
    message = refused(no_time)
    assert "no time column" in message and "--velocity" in message and "header: x_mm,force_N" in message
    with_time = write(tmp_path, "t_s,x_mm,force_N\n0,0,0\n1,1,1\n", "t.csv")
    assert "ambiguous" in refused(with_time, Format(velocity_mm_s=2.0))
    backwards = write(tmp_path, "x_mm,force_N\n0,0\n2,1\n1,1\n", "b.csv")
    assert "line 4: x decreases" in refused(backwards, Format(velocity_mm_s=2.0))
    counting_down = write(tmp_path, "x_mm,force_N\n0,0\n-1,0.5\n-2,1\n", "d.csv")
    assert "--x-sign -1" in refused(counting_down, Format(velocity_mm_s=2.0))


# --- plausibility ------------------------------------------------------------------------------------------

def shifted(ref, **changes):
    fields = {name: getattr(ref, name) for name in ref.columns}
    return Reference(**dict(fields, **changes))


def refuses(ref, *words, **kwargs):
    with pytest.raises(InputError) as e:
        check_plausible(ref, **kwargs)
    assert "\n" not in str(e.value)
    for w in words:
        assert w in str(e.value)


def test_plausible_recording_passes():
    assert check_plausible(puncture()) == []


def test_a_clock_of_the_rigs_own_is_fine_its_span_capped():
    """Time counts from the first sample: a log's clock may start anywhere (a trigger's negative time, the epoch)."""
    ref = puncture(rate_hz=100.0, seconds=10.0, velocity=1.0)
    for offset in (-5.0, 1.766e9):
        assert check_plausible(shifted(ref, t_s=ref.t_s + offset)) == []
    longer = puncture(rate_hz=10.0, seconds=MAX_SIMULATED_S + 1.0, velocity=0.1)
    refuses(shifted(longer, t_s=longer.t_s + 1e3), f"spans {longer.t_s[-1] - longer.t_s[0]:.6g} s",
            f"{MAX_SIMULATED_S:g} s simulation cap")


def test_milliseconds_read_as_seconds_refused():
    ref = puncture()
    refuses(shifted(ref, t_s=ref.t_s * 1e3), "--time-unit ms")


@pytest.mark.parametrize("rate_hz", [20.0, 200_000.0])
def test_sample_rate_outside_the_usual_range_warns(rate_hz):
    notes = check_plausible(puncture(rate_hz=rate_hz, seconds=max(2.0, 60.0 / rate_hz)))
    assert len(notes) == 1 and "Hz" in notes[0]


def test_repeated_timestamps_read_at_their_distinct_rate():
    """A 2 kHz log stamped in whole milliseconds repeats every time: its rate is its distinct times', 1 kHz."""
    t = np.repeat(np.arange(2000) * 0.001, 2)
    assert check_plausible(Reference(t, 10 * t, 0.004 * (10 * t) ** 2 + 0.01 * np.sin(t))) == []
    assert "sampled at 10 Hz" in " ".join(check_plausible(Reference(np.repeat(t[::200], 2), np.repeat(10 * t[::200], 2),
                                                                    np.repeat(0.004 * (10 * t[::200]) ** 2, 2))))


def test_huge_force_refused():
    ref = puncture()
    refuses(shifted(ref, force_N=ref.force_N * 1e3), f"{MAX_FORCE_N:g} N", "--force-unit mN")
    refuses(shifted(ref, force_N=ref.force_N * 1e9), f"{MAX_FORCE_N:g} N", "check its unit")


def test_an_insertion_toward_negative_x_suggests_the_sign_flag():
    ref = puncture()
    refuses(shifted(ref, x_mm=-ref.x_mm), "below its start", "--x-sign -1")
    refuses(shifted(ref, x_mm=5.0 - ref.x_mm), "below its start", "--x-sign -1")
    retracted = np.concatenate([ref.x_mm[: ref.x_mm.size // 2], ref.x_mm[ref.x_mm.size // 2 - 1:: -1]])
    assert check_plausible(shifted(ref, x_mm=retracted)) == []  # in and back out: it advanced first


def test_negative_force_suggests_the_sign_flag():
    ref = puncture()
    refuses(shifted(ref, force_N=-ref.force_N - 0.5), "negative throughout", "--force-sign -1")
    refuses(shifted(ref, force_N=-ref.force_N), "never rises", "--force-sign -1")


def test_force_that_never_rises_refused():
    ref = puncture()
    flat = np.random.default_rng(1).normal(1.0, 0.01, ref.t_s.size)
    refuses(shifted(ref, force_N=flat), "never rises", "noise")


def test_displacement_beyond_the_feed_suggests_micrometres():
    ref = puncture()
    refuses(shifted(ref, x_mm=ref.x_mm * 1e3), "140 mm feed", "--x-unit um")
    refuses(shifted(ref, x_mm=ref.x_mm * 1e6), "140 mm feed", "check its unit")
    refuses(ref, "feed", feed_range_mm=(0.0, 10.0))


def test_tiny_displacement_suggests_metres_only_when_it_fits():
    ref = puncture()
    refuses(shifted(ref, x_mm=ref.x_mm * 1e-3), "--x-unit m")
    with pytest.raises(InputError) as e:
        check_plausible(shifted(ref, x_mm=ref.x_mm * 1e-7))
    assert "--x-unit" not in str(e.value) and "barely moves" in str(e.value)


# --- command-line flags ------------------------------------------------------------------------------------

def parser(velocity=False):
    p = argparse.ArgumentParser()
    shared.add_recording_format(p)
    if velocity:
        p.add_argument("--velocity", type=float, default=None)
    return p


def test_flags_make_a_format():
    args = parser().parse_args(["--columns", "t_s=time, x_mm=2,force_N=fz", "--x-unit", "m",
                                "--time-unit", "ms", "--force-sign", "-1", "--delimiter", "tab", "--x-sign", "-1",
                                "--force-unit", "mN"])
    assert formats.from_args(args) == Format(columns={"t_s": "time", "x_mm": 2, "force_N": "fz"}, x_unit="m",
                                             time_unit="ms", force_sign=-1, delimiter="\t", x_sign=-1,
                                             force_unit="mN")
    assert formats.from_args(parser().parse_args([])) == Format()
    assert formats.from_args(parser().parse_args(["--no-header"])).header is False


def test_velocity_flag_gives_time(tmp_path):
    flags = ["--columns", "x_mm=0,force_N=1", "--no-header", "--velocity", "2"]
    args = parser(velocity=True).parse_args(flags)
    fmt = formats.from_args(args)
    assert fmt.velocity_mm_s == 2.0
    np.testing.assert_allclose(read(write(tmp_path, "1,0\n3,1\n"), fmt).t_s, [0, 1])


@pytest.mark.parametrize("columns, words", [
    ("time=t", "unknown name 'time'"),
    ("t_s=", "t_s has no file column"),
    ("t_s", "t_s has no file column"),
    ("t_s=a,t_s=b", "t_s is given twice"),
])
def test_bad_columns_flag(columns, words):
    with pytest.raises(InputError, match=words):
        formats.from_args(parser().parse_args(["--columns", columns]))


def test_every_flag_help_states_units():
    p = parser()
    for action in p._actions:
        if action.dest in ("x_unit", "time_unit", "force_sign", "columns"):
            assert any(u in action.help for u in ("mm", " s ", "ms", " N", "units")), action.dest
