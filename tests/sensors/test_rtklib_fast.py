"""The bulk .pos parser and the decimal-field kernel (sensors.rtklib) against the per-line parser.

read_pos(bulk=True) must give the per-line parser's result bit for bit (every column, its dtype,
the header, time system and form, the bad lines) on the real files and on files made here; on
the files it must decline (anything the per-line rules reject or read differently) it must hand
over to the per-line parser.  The kernel is checked against Python's float on random decimals.
pos_to_fixes is checked against a plain per-record conversion written here.
"""

import datetime
import math

import numpy as np
import pytest

from hybridnav.core import _jit
from hybridnav.core.constants import rad_to_deg
from hybridnav.sensors.records import GnssFix
from hybridnav.sensors.rtklib import (
    RtklibFormatError, decimal_fields, gga_quality_from_rtklib_q, pos_to_fixes, read_pos)

from conftest import SHARED_DATA, shared_path

HEADER = ("%  GPST            latitude(deg) longitude(deg) height(m) Q  ns  sdn(m)  sde(m)  sdu(m)"
          "  sdne(m)  sdeu(m)  sdun(m) age(s)  ratio  vn(m/s)  ve(m/s)  vu(m/s)  sdvn  sdve  sdvu"
          "  sdvne  sdveu  sdvun")
SHORT_HEADER = "%  GPST   latitude(deg) longitude(deg) height(m) Q ns vn(m/s) ve(m/s) vu(m/s)"


def _line(t, lat=40.0966268, lon=-105.1474483, h=1601.474, q=1, ns=21, vel=(0.01, -0.002, 0.009)):
    """A calendar line as RTKLIB writes it (``t`` POSIX seconds in the file's time system)."""
    d = datetime.datetime.fromtimestamp(round(t, 3), tz=datetime.timezone.utc)
    return ("%04d/%02d/%02d %02d:%02d:%06.3f %.7f %.7f %.4f %d %d 0.0099 0.0099 0.0100 0.0000 "
            "0.0000 0.0000 0.0000 0.0000 %.4f %.4f %.4f 0.0587 0.0587 0.0587 0.0000 0.0000 0.0000"
            % (d.year, d.month, d.day, d.hour, d.minute, d.second + d.microsecond / 1e6,
               lat, lon, h, q, ns, vel[0], vel[1], vel[2]))


T0 = datetime.datetime(2025, 7, 8, 19, 34, 18, 499000, tzinfo=datetime.timezone.utc).timestamp()


def _good_lines(n=40, t0=T0, step=0.25, seed=0):
    rng = np.random.default_rng(seed)
    return [_line(t0 + step * k, lat=40 + rng.uniform(-1, 1), lon=-105 + rng.uniform(-1, 1),
                  h=rng.uniform(-100, 4000), q=int(rng.integers(0, 8)), ns=int(rng.integers(0, 40)),
                  vel=rng.uniform(-30, 30, 3)) for k in range(n)]


def _write(tmp_path, lines, name="sol.pos", newline="\n", end="\n"):
    path = tmp_path / name
    path.write_bytes((newline.join(lines) + end).encode("latin-1"))
    return path


def _same(a, b):
    assert list(a.keys()) == list(b.keys())
    for k in a.keys():
        assert a[k].dtype == b[k].dtype and a[k].shape == b[k].shape, k
        assert a[k].tobytes() == b[k].tobytes(), k
    assert a.header == b.header and a.time_system == b.time_system
    assert a.time_format == b.time_format
    assert [(x.line, x.reason, x.text) for x in a.bad_lines] == [
        (x.line, x.reason, x.text) for x in b.bad_lines]


def _read_both(path):
    """(bulk-first result, per-line result, per-line error) of one file; errors must agree."""
    try:
        lines = read_pos(path, bulk=False)
    except RtklibFormatError as exc:
        with pytest.raises(RtklibFormatError) as info:
            read_pos(path)
        assert str(info.value) == str(exc)
        return None, None
    fast = read_pos(path)
    _same(fast, lines)
    return fast, lines


needs_jit = pytest.mark.skipif(not _jit.ENABLED, reason="numba not active (HYBRIDNAV_NO_JIT "
                               "set or numba missing): the kernel is not used")


# ---------------------------------------------------------------- real files

@pytest.mark.parametrize("folder, name", [("drive_0708", "gnss_1934_sf.pos"),
                                          ("walk_0827", "gnss_1730_sf.pos")])
def test_real_files_bulk_equals_per_line(folder, name):
    fast, lines = _read_both(shared_path("gnss_imu", folder, name))
    assert fast.parsed_by == "bulk" and lines.parsed_by == "lines"
    assert fast.bad_lines == [] and len(fast) > 500


# ---------------------------------------------------------------- files the bulk parser reads

def _variants():
    good = _good_lines()
    week = []
    for k in range(30):  # week/tow form, GPS week 2374
        sow = 2 * 86400 + 70458.499 + 0.2 * k
        week.append("2374 %10.3f" % sow + _line(T0 + k)[23:])
    header_week = HEADER.replace("%  GPST      ", "%  GPST              ")
    return {
        "plain": ([HEADER] + good, {}),
        "crlf": ([HEADER] + good, {"newline": "\r\n"}),
        "no final newline": ([HEADER] + good, {"end": ""}),
        "blank lines and a late comment": (
            ["% program : RTKPOST", "", HEADER, ""] + good[:20] + ["", "% a comment"]
            + good[20:] + ["", "   "], {}),
        "tabs and trailing blanks": (
            [HEADER] + [ln.replace(" ", "\t", 3) + "  \t" for ln in good], {}),
        "exponents and signs": (
            [HEADER] + [ln.replace(" 0.0000 ", " 0e0 ", 1).replace(" 0.0099 ", " +9.9E-3 ", 1)
                        for ln in good], {}),
        "long mantissas": (
            [HEADER] + [ln.replace(" 0.0099 ", " 0.00989949493661166534 ", 1) for ln in good], {}),
        "leap day and new year": (
            [HEADER] + _good_lines(20, t0=datetime.datetime(2024, 2, 28, 23, 59, 58, tzinfo=
                                   datetime.timezone.utc).timestamp(), step=0.5)
            + _good_lines(6, t0=datetime.datetime(2024, 12, 31, 23, 59, 59, tzinfo=
                                 datetime.timezone.utc).timestamp(), step=0.5), {}),
        "utc": ([HEADER.replace("GPST", "UTC ")] + good, {}),
        "jst": ([HEADER.replace("GPST", "JST ")] + good, {}),
        "geodetic": (["% (lat/lon/height=WGS84/geodetic,Q=1:fix)", HEADER] + good, {}),
        "few columns": ([SHORT_HEADER] + [" ".join(ln.split()[:7] + ln.split()[16:19])
                                          for ln in good], {}),
        "week tow": ([header_week] + week, {}),
        "one epoch": ([HEADER] + good[:1], {}),
        "seconds 60.5 (a leap second written as such)": (
            [HEADER, good[0].replace(":18.499", ":59.999"), good[0].replace(":18.499", ":60.500")],
            {}),
    }


@pytest.mark.parametrize("case", list(_variants()))
def test_bulk_reads_valid_variants_exactly(tmp_path, case):
    lines, kw = _variants()[case]
    fast, per_line = _read_both(_write(tmp_path, lines, **kw))
    assert fast.parsed_by == "bulk"
    assert len(fast) == len([ln for ln in lines if ln.strip() and not ln.startswith("%")])


# ---------------------------------------------------------------- files it must decline

def _declined():
    good = _good_lines(12)

    def edit(k, idx, value):
        """The file with token ``idx`` of data line ``k`` replaced."""
        tokens = good[k].split(" ")
        tokens[idx] = value
        return [HEADER] + good[:k] + [" ".join(tokens)] + good[k + 1:]

    date, tod = good[3].split(" ")[:2]
    week_header = HEADER.replace("%  GPST      ", "%  GPST              ")
    return {
        "truncated line": [HEADER] + good[:3] + [good[3].rsplit(" ", 3)[0]] + good[4:],
        "letter in a value": edit(2, 4, "16O1.0"),
        "quality 9": edit(5, 5, "9"),
        "quality 1.5": edit(4, 5, "1.5"),
        "ns negative": edit(4, 6, "-3"),
        "ns 2.5": edit(4, 6, "2.5"),
        "month 13": edit(3, 0, date[:5] + "13" + date[7:]),
        "february 30": edit(3, 0, date[:5] + "02/30"),
        "year 0": edit(0, 0, "0000" + date[4:]),
        "hour 24": edit(3, 1, "24" + tod[2:]),
        "minute 60": edit(3, 1, tod[:3] + "60" + tod[5:]),
        "seconds 61.5": edit(3, 1, tod[:6] + "61.500"),
        "seconds with an exponent": edit(3, 1, tod[:6] + "1.9e1"),
        "time repeats": [HEADER] + good[:6] + [good[5]] + good[6:],
        "time goes back": [HEADER] + good[:6] + [good[2]] + good[6:],
        "mixed time forms": [HEADER] + good[:4] + ["2374 %10.3f" % 229259.0 + good[4][23:]],
        "week with a point": [week_header] + ["2374.0 %10.3f" % (229259.0 + k) + good[k][23:]
                                              for k in range(5)],
        "week with a sign": [week_header] + ["+2374 %10.3f" % (229259.0 + k) + good[k][23:]
                                             for k in range(5)],
        "week alone on the last line": [week_header] + ["2374 %10.3f" % (229259.0 + k)
                                                        + good[k][23:] for k in range(3)]
                                       + ["2374"],
        "data line led by a blank": [HEADER] + good[:4] + ["  " + good[4]] + good[5:],
        "form feed in a header line": ["% program\x0c RTKPOST", HEADER] + good,
        "lone carriage return": [HEADER] + good[:4] + [good[4] + "\r" + good[5]] + good[6:],
        "non-ascii byte": [HEADER] + good[:4] + [good[4] + " \xb5"] + good[5:],
        "infinite value": edit(2, 7, "1e999"),
        "nan": edit(2, 7, "nan"),
        "underscore in a number (Python float reads it)": edit(2, 4, "1_601.5"),
        "slash in a value": edit(2, 7, "0/0099"),
        "colon in a value": edit(2, 7, "0:0099"),
        "unit separator between date and time": [HEADER] + good[:2] + [
            good[2].replace(" ", "\x1f", 1)] + good[3:],
        "short date": edit(2, 0, date[:5] + "7" + date[7:]),
        "no data": [HEADER, "% only comments"],
        "no header": good,
    }


@pytest.mark.parametrize("case", list(_declined()))
def test_bulk_declines_what_the_per_line_rules_reject(tmp_path, case):
    path = _write(tmp_path, _declined()[case])
    fast, per_line = _read_both(path)
    if fast is not None:
        assert fast.parsed_by == "lines"


def test_bad_lines_of_a_declined_file_are_named(tmp_path):
    path = _write(tmp_path, _declined()["february 30"])
    pos = read_pos(path)
    assert pos.parsed_by == "lines" and [b.line for b in pos.bad_lines] == [5]
    assert "bad date" in pos.bad_lines[0].reason


def test_fuzzed_files_bulk_equals_per_line(tmp_path):
    """Random byte edits of a valid file: the two parsers never disagree."""
    rng = np.random.default_rng(7)
    base = ("\n".join([HEADER] + _good_lines(15)) + "\n").encode()
    alphabet = b"0123456789.-+eE/: \t\r\n%x"
    kinds = {"bulk": 0, "lines": 0}
    for trial in range(300):
        data = bytearray(base)
        for _ in range(int(rng.integers(1, 4))):
            pos = int(rng.integers(len(HEADER) + 1, len(data)))
            byte = alphabet[int(rng.integers(0, len(alphabet)))]
            op = int(rng.integers(0, 3))
            if op == 0:
                data[pos] = byte
            elif op == 1:
                del data[pos]
            else:
                data.insert(pos, byte)
        path = tmp_path / ("f%d.pos" % trial)
        path.write_bytes(bytes(data))
        fast, _ = _read_both(path)
        if fast is not None:
            kinds[fast.parsed_by] += 1
    assert kinds["bulk"] > 20 and kinds["lines"] > 100  # both paths exercised


# ---------------------------------------------------------------- the kernel

def _kernel_lines(tokens_per_line, sep=b" "):
    lines = [sep.join(t) for t in tokens_per_line]
    text = b"\n".join(lines)
    buf = np.frombuffer(text, dtype=np.uint8)
    lengths = np.array([len(x) for x in lines])
    starts = np.concatenate(([0], np.cumsum(lengths + 1)[:-1]))
    return buf, starts, starts + lengths


@needs_jit
def test_kernel_matches_python_float_bits():
    rng = np.random.default_rng(3)
    tokens = []
    for _ in range(20000):
        n_int = int(rng.integers(0, 9))
        n_frac = int(rng.integers(0, 16 - max(n_int, 1)))
        digits = "".join(str(d) for d in rng.integers(0, 10, n_int + n_frac))
        if not digits:
            digits = "0"
            n_int = 1
        sign = ["", "-", "+"][int(rng.integers(0, 3))]
        point = "." if (n_frac or rng.integers(0, 2)) else ""
        tokens.append(sign + digits[:n_int] + point + digits[n_int:])
    tokens += ["-0.000", "0", ".5", "5.", "+.25", "-7.", "000123.4500", "999999999999999",
               "0.000000000000000000001", "900719925474.099", "0.1", "0.3"]
    rows = [tokens[i:i + 4] for i in range(0, len(tokens) - len(tokens) % 4, 4)]
    buf, starts, ends = _kernel_lines([[t.encode() for t in r] for r in rows])
    values, ok = decimal_fields(buf, starts, ends, 4, b" ", True)
    assert ok.all()
    expected = np.array([[float(t) for t in r] for r in rows])
    assert values.tobytes() == expected.tobytes()  # -0.0 included


@needs_jit
def test_kernel_declines_what_it_cannot_convert_exactly():
    cases = {
        b"1e5": False, b"1.2.3": False, b"": False, b"-": False, b".": False, b"+-1": False,
        b"1234567890123456": False,  # 16 significant digits
        b"0.00000000000000000000001": False,  # 23 fraction digits
        b"12x": False, b"0x10": False, b"1_0": False, b"inf": False, b"0001234567890.12345": True,
    }
    buf, starts, ends = _kernel_lines([[b"1", t] for t in cases])
    _, ok = decimal_fields(buf, starts, ends, 2, b" ", True)
    assert ok.tolist() == list(cases.values())
    # comma mode: exactly one comma between fields, none leading or trailing
    rows = [b"1,2,3", b"1,,3", b",1,2", b"1,2,", b"1, 2,3", b"1,2", b"1,2,3,4"]
    text = b"\n".join(rows)
    lengths = np.array([len(r) for r in rows])
    starts = np.concatenate(([0], np.cumsum(lengths + 1)[:-1]))
    values, ok = decimal_fields(np.frombuffer(text, dtype=np.uint8), starts, starts + lengths, 3,
                                b",", False)
    assert ok.tolist() == [True, False, False, False, False, False, False]
    assert values[0].tolist() == [1.0, 2.0, 3.0]


def test_kernel_absent_without_numba(monkeypatch):
    from hybridnav.sensors import rtklib
    monkeypatch.setattr(rtklib, "JIT_ENABLED", False)
    buf, starts, ends = _kernel_lines([[b"1", b"2"]])
    assert decimal_fields(buf, starts, ends, 2, b" ", True) == (None, None)


def test_bulk_without_kernel_equals_per_line(tmp_path, monkeypatch):
    from hybridnav.sensors import rtklib
    monkeypatch.setattr(rtklib, "JIT_ENABLED", False)
    for case in ("plain", "crlf", "exponents and signs", "week tow", "leap day and new year"):
        lines, kw = _variants()[case]
        fast, _ = _read_both(_write(tmp_path, lines, name=case.replace(" ", "_") + ".pos", **kw))
        assert fast.parsed_by == "bulk"


# ---------------------------------------------------------------- pos_to_fixes

def _reference_fixes(pos):
    """GnssFix records built one by one from the documented rules (pos_to_fixes docstring)."""
    c = pos.columns
    out = []
    for i in range(len(pos)):
        t = float(c["t_s"][i])
        whole = math.floor(t)
        day = datetime.datetime.fromtimestamp(whole, tz=datetime.timezone.utc)
        vn, ve = float(c["vel_north_mps"][i]), float(c["vel_east_mps"][i])
        q = int(c["q"][i])
        out.append(GnssFix(
            t_s=t, tod_s=(whole % 86400) + round(t - whole, 6), date_ymd=(day.year, day.month,
                                                                           day.day),
            lat_deg=float(c["lat_deg"][i]), lon_deg=float(c["lon_deg"][i]),
            alt_hae_m=float(c["alt_hae_m"][i]), alt_msl_m=None,
            speed_mps=math.hypot(vn, ve), track_deg=rad_to_deg(math.atan2(ve, vn)) % 360.0,
            vel_north_mps=vn, vel_east_mps=ve, vel_down_mps=-float(c["vel_up_mps"][i]),
            fix_quality=gga_quality_from_rtklib_q(q), valid=q != 0, num_sats=int(c["num_sats"][i]),
            sigma_north_m=float(c["sigma_north_m"][i]), sigma_east_m=float(c["sigma_east_m"][i]),
            sigma_down_m=float(c["sigma_up_m"][i]), sentences="RTKLIB-POS",
            **{"sigma_vel_%s_mps" % ours: float(c["sigma_vel_%s_mps" % theirs][i])
               for ours, theirs in (("north", "north"), ("east", "east"), ("down", "up"))
               if "sigma_vel_%s_mps" % theirs in c}))
    return out


def _assert_same_fixes(fixes, ref):
    assert len(fixes) == len(ref)
    for f, r in zip(fixes, ref):
        assert isinstance(f, GnssFix)
        for name in GnssFix.FIELDS:
            a, b = getattr(f, name), getattr(r, name)
            assert type(a) is type(b) and a == b, name


def test_pos_to_fixes_equals_record_by_record_conversion(tmp_path):
    # crosses midnight and a new year in UTC (GPST 00:00:10 is 23:59:52 UTC); qualities 0..7
    t0 = datetime.datetime(2025, 1, 1, 0, 0, 10, tzinfo=datetime.timezone.utc).timestamp()
    pos = read_pos(_write(tmp_path, [HEADER] + _good_lines(60, t0=t0, step=0.5, seed=4)))
    fixes = pos_to_fixes(pos)
    _assert_same_fixes(fixes, _reference_fixes(pos))
    assert {f.date_ymd for f in fixes} == {(2024, 12, 31), (2025, 1, 1)}


def test_pos_to_fixes_real_drive():
    pos = read_pos(shared_path("gnss_imu", "drive_0708", "gnss_1934_sf.pos"))
    _assert_same_fixes(pos_to_fixes(pos), _reference_fixes(pos))


@pytest.mark.parametrize("block_lines", [1, 3, 1000])
def test_the_bulk_parser_in_blocks_equals_the_per_line_parser(tmp_path, monkeypatch, block_lines):
    """Blocks of a few lines (header repeated in front of each): the same solution, line numbers and
    header as the per-line parser, on the real file and on one with a comment line among the data."""
    import hybridnav.sensors.rtklib as rtk

    monkeypatch.setattr(rtk, "_BULK_BLOCK_LINES", block_lines)
    real = shared_path("gnss_imu", "drive_0708", "gnss_1934_sf.pos")
    text = real.read_text().splitlines()
    first_data = next(i for i, line in enumerate(text) if not line.startswith("%"))
    made = text[:first_data + 7] + ["% a comment among the data", ""] + text[first_data + 7:first_data + 40]
    path = tmp_path / "made.pos"
    path.write_text("\n".join(made) + "\n")
    for p in (real, path):
        fast, lines = read_pos(p), read_pos(p, bulk=False)
        assert fast.parsed_by == "bulk"
        assert set(fast.columns) == set(lines.columns)
        for name in lines.columns:
            np.testing.assert_array_equal(fast.columns[name], lines.columns[name], err_msg=name)
        assert fast.header == lines.header and fast.bad_lines == lines.bad_lines == []


def test_the_bulk_parser_in_blocks_refuses_time_going_back_across_blocks(tmp_path, monkeypatch):
    import hybridnav.sensors.rtklib as rtk

    monkeypatch.setattr(rtk, "_BULK_BLOCK_LINES", 2)
    text = shared_path("gnss_imu", "drive_0708", "gnss_1934_sf.pos").read_text().splitlines()
    first_data = next(i for i, line in enumerate(text) if not line.startswith("%"))
    made = text[:first_data] + [text[first_data + 2], text[first_data + 3], text[first_data], text[first_data + 1]]
    path = tmp_path / "back.pos"
    path.write_text("\n".join(made) + "\n")
    fast, lines = read_pos(path), read_pos(path, bulk=False)
    assert fast.parsed_by == "lines"  # the blocks parse alone; their order is the per-line parser's case
    assert [b.line for b in fast.bad_lines] == [b.line for b in lines.bad_lines] and fast.bad_lines


# ---------------------------------------------------------------- HYBRIDNAV_NO_JIT

_NO_JIT_SCRIPT = r"""
import json, sys
import numpy as np
from hybridnav.sensors.rtklib import pos_to_fixes, read_pos
out = {}
for i, path in enumerate(sys.argv[2:]):
    pos = read_pos(path)
    np.savez(sys.argv[1] + "_%d.npz" % i, **pos.columns)
    out[path] = {"parsed_by": pos.parsed_by, "header": pos.header, "time_system": pos.time_system,
                 "time_format": pos.time_format,
                 "bad": [[b.line, b.reason, b.text] for b in pos.bad_lines],
                 "fixes": [f.as_dict() for f in pos_to_fixes(pos)]}
out["numba_imported"] = "numba" in sys.modules
print(json.dumps(out))
"""


def test_no_jit_reads_the_same_without_importing_numba(tmp_path):
    """HYBRIDNAV_NO_JIT=1 in a fresh interpreter: rtklib never imports numba (its kernel goes
    through core._jit.jit) and read_pos/pos_to_fixes give this process's results bit for bit."""
    import json
    import os
    import subprocess
    import sys

    made = _write(tmp_path, [HEADER] + _good_lines(60, seed=7), name="made.pos")
    odd = _write(tmp_path, [HEADER] + _good_lines(5, seed=8) + ["2025/07/08 19:40:00.000 1 2"],
                 name="bad_line.pos")
    paths = [made, odd]
    real = SHARED_DATA / "gnss_imu" / "drive_0708" / "gnss_1934_sf.pos"
    if real.exists():  # the real drive too when ../shared is there (the made files always)
        paths.append(real)
    env = dict(os.environ, HYBRIDNAV_NO_JIT="1")
    res = subprocess.run([sys.executable, "-c", _NO_JIT_SCRIPT, str(tmp_path / "cols")]
                         + [str(p) for p in paths], env=env, capture_output=True, text=True,
                         timeout=300, check=True)
    got = json.loads(res.stdout)
    assert got["numba_imported"] is False
    for i, path in enumerate(paths):
        ref = read_pos(path)
        sub = got[str(path)]
        assert sub["parsed_by"] == ref.parsed_by
        assert (sub["header"], sub["time_system"], sub["time_format"]) == (
            ref.header, ref.time_system, ref.time_format)
        assert sub["bad"] == [[b.line, b.reason, b.text] for b in ref.bad_lines]
        # JSON keeps every float exactly (shortest repr round trip)
        assert sub["fixes"] == json.loads(json.dumps([f.as_dict() for f in pos_to_fixes(ref)]))
        with np.load(str(tmp_path / "cols") + "_%d.npz" % i) as cols:
            assert sorted(cols.files) == sorted(ref.keys())
            for name in ref.keys():
                a, b = cols[name], ref[name]
                assert a.dtype == b.dtype and a.tobytes() == b.tobytes(), (path, name)
