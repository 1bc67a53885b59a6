"""GPS week-number rollover and untrusted RMC dates (``hybridnav.sensors.nmea``, module docstring).

References, independent of the decoder: the calendar arithmetic of :mod:`datetime` (GPS week 1024
starts 1980-01-06 + 1024 weeks = 1999-08-22, week 2048 starts 2019-04-07), and gpsd's own decoding
(``.chk``) of three real logs from receivers caught by the April 2019 rollover.

What the ``.chk`` files say (read from them, 2019 logs of gpsd's regression suite):

* ``gp-320fw-2019-04-06-overflow.log``: the receiver was not restarted and keeps the right date;
  all 52 timed TPVs are 2019-04-06T23:57:24-43Z.  Nothing to correct: we decode it as before.
* ``gp-320fw-2019-04-07-coldboot.log``: before the reboot 2019-04-07T00:03:45.030Z.  After it, the
  RMCs have status V and garbage dates (161206, 300910, 250910, 260910): gpsd takes neither time
  nor date from a status-V RMC, so its TPVs repeat 2019-04-07T00:03:45.030Z; then
  2019-04-07T00:04:27Z from a GGA (the last good date, the GGA's time of day); then, once a ZDA
  says 1999-08-22, ``1999-08-22T00:04:29Z`` ... ``00:04:35Z``: gpsd does *not* undo the rollover
  when it replays a regression log (``gpsd_utc_resolve`` in ``gpsd/timebase.c`` returns before its
  1024-week check when ``session->regression`` is set), so there the right time is the .chk's
  plus 1024 weeks.
* ``april6_2019.log`` (Telit HE910, "Bad year just after 6 Apr 2019 GPS week rollover"):
  ``1999-08-22T00:02:31.420Z``, the same case.

Each TPV whose time of day is the time field of the sentence it follows (gpsd took its time from
that sentence) must be our fix's ``t_s`` at that time of day, to 1 ms, plus 1024 weeks when its
date lies in the corrected window; a TPV without time must meet a fix with ``t_s`` None.
"""

import datetime as dt
import json

import pytest

from conftest import shared_path
from hybridnav.sensors.nmea import (NmeaReader, NmeaStats, checksum, check_rollover_pivot,
                                    decode_bytes, undo_week_rollover)
from test_nmea_gpsd import _sentence_tod

UTC = dt.timezone.utc
GPS_EPOCH = dt.date(1980, 1, 6)
WEEK_1024 = GPS_EPOCH + dt.timedelta(weeks=1024)
ERA = dt.timedelta(weeks=1024)
PIVOT = dt.date(2000, 1, 1)  # the documented default


def _mk(body):
    return "$%s*%02X\r\n" % (body, checksum(body))


def _posix(y, mo, d, h=0, mi=0, s=0.0):
    return dt.datetime(y, mo, d, h, mi, tzinfo=UTC).timestamp() + s


def _iso_posix(t):
    return dt.datetime.fromisoformat(t.replace("Z", "+00:00")).timestamp()


# ------------------------------------------------------------------ calendar and rule

def test_gps_week_calendar():
    assert WEEK_1024 == dt.date(1999, 8, 22) and WEEK_1024 + ERA == dt.date(2019, 4, 7)
    assert ERA.days == 7168


@pytest.mark.parametrize("date, pivot, moved", [
    ((1999, 8, 22), (2000, 1, 1), True),     # GPS week 1024 itself
    ((1999, 12, 31), (2000, 1, 1), True),    # last day before the default pivot
    ((2000, 1, 1), (2000, 1, 1), False),     # the pivot is the first date kept
    ((1999, 8, 21), (2000, 1, 1), False),    # before week 1024: not one wrap
    ((1994, 3, 23), (2000, 1, 1), False),    # the classic NMEA example
    ((1980, 1, 5), (2000, 1, 1), False),     # MTK's no-date placeholder
    ((2001, 6, 6), (2000, 1, 1), False),     # garmin48.log, the corpus' earliest genuine date
    ((2005, 6, 14), (2017, 1, 1), True),     # gpsd's pivot for recent receivers
    ((2016, 12, 31), (2017, 1, 1), True),
    ((2017, 1, 1), (2017, 1, 1), False),
    ((2019, 3, 28), (2019, 4, 7), True),     # the widest window: one full era
])
def test_undo_week_rollover_window(date, pivot, moved):
    want = dt.date(*date) + (ERA if moved else dt.timedelta(0))
    assert undo_week_rollover(date, pivot) == (want.year, want.month, want.day)


@pytest.mark.parametrize("pivot", [(1999, 8, 22), (2019, 4, 8), (1990, 1, 1), "2000-01-01", (2000, 13),
                                   (2000, 13, 1), (2000, 1, 0), 2000])
def test_pivot_out_of_range_is_refused(pivot):
    with pytest.raises(ValueError):
        check_rollover_pivot(pivot)
    with pytest.raises(ValueError):
        NmeaReader(rollover_pivot_ymd=pivot)


# ------------------------------------------------------------------ synthetic sentences

RMC_1999 = _mk("GPRMC,000425.00,A,4808.9993,N,01135.0798,E,000.1,000.0,220899,003.0,E,A")


def test_rmc_dated_1999_08_22_from_a_2019_04_07_receiver():
    (fix,), st = decode_bytes(RMC_1999.encode())
    assert fix.date_ymd == (2019, 4, 7)
    assert fix.t_s == pytest.approx(_posix(2019, 4, 7, 0, 4, 25.0), abs=1e-6)
    assert fix.t_s == pytest.approx(_posix(1999, 8, 22, 0, 4, 25.0) + ERA.total_seconds(), abs=1e-6)
    assert st.warnings == {"gps_week_rollover": 1} and st.rejected == {}
    # gpsd's pivot corrects it too; None reports the date as sent, without a warning
    (fix,), st = decode_bytes(RMC_1999.encode(), rollover_pivot_ymd=(2017, 1, 1))
    assert fix.date_ymd == (2019, 4, 7) and st.warnings == {"gps_week_rollover": 1}
    (fix,), st = decode_bytes(RMC_1999.encode(), rollover_pivot_ymd=None)
    assert fix.date_ymd == (1999, 8, 22) and st.warnings == {}


def test_zda_dated_1999_is_corrected_and_lends_its_date():
    data = _mk("GPZDA,000427.00,22,08,1999,,") + _mk(
        "GPGGA,000428.00,4808.9993,N,01135.0798,E,1,04,01.4,00460.0,M,0046.2,M,,")
    reader = NmeaReader()
    (zda, _gga) = reader.feed(data.encode())
    assert zda.date_ymd == (2019, 4, 7) and reader.stats.warnings == {"gps_week_rollover": 1}
    (fix,), _ = decode_bytes(data.encode())
    assert fix.date_ymd == (2019, 4, 7) and fix.t_s == pytest.approx(_posix(2019, 4, 7, 0, 4, 28.0))


def test_void_rmc_date_gives_way_to_the_trusted_one():
    good = _mk("GPRMC,000345.03,A,4808.9993,N,01135.0798,E,000.1,000.0,070419,003.0,E,A")
    void = _mk("GPRMC,000346.00,V,0000.0000,N,00000.0000,E,,,161206,,,N")
    fixes, st = decode_bytes((good + void).encode())
    assert [f.date_ymd for f in fixes] == [(2019, 4, 7), (2019, 4, 7)]
    assert fixes[1].valid is False and st.warnings == {"void_rmc_date": 1}
    # before any trusted date, a void RMC's date is all there is (MTK's 1980-01-05): kept
    fixes, st = decode_bytes((void + good).encode())
    assert [f.date_ymd for f in fixes] == [(2006, 12, 16), (2019, 4, 7)] and st.warnings == {}


# ------------------------------------------------------------------ real logs against gpsd

def _tpvs(chk_path):
    """Every TPV of a .chk (any mode) with the echoed sentence it follows."""
    out, last = [], None
    with open(chk_path, encoding="latin-1") as fh:
        for ln in fh:
            ln = ln.rstrip("\r\n")
            if ln.startswith("{"):
                j = json.loads(ln)
                if j.get("class") == "TPV" and last is not None:
                    out.append({"tpv": j, "after": last, "stod": _sentence_tod(last)})
            else:
                p = ln.rfind("$")
                last = ln[p:] if p >= 0 else None
    return out


def _fix_at(fixes, tod):
    hits = [f for f in fixes if f.tod_s is not None and abs(f.tod_s - tod) <= 0.005]
    assert hits, tod
    return hits[0]


def _expected_t(iso):
    """gpsd's time, plus 1024 weeks when it lies in the window gpsd leaves alone on replay."""
    t = _iso_posix(iso)
    if WEEK_1024 <= dt.date.fromisoformat(iso[:10]) < PIVOT:
        t += ERA.total_seconds()
    return t


def _compare(name):
    """Match every timed TPV taken from its sentence; returns (fixes, stats, counts).

    The TPVs without time (gpsd knows no date yet) and those with a time older than their
    sentence's (gpsd kept it) are returned, each with our fix of that sentence, for the caller.
    """
    log = shared_path("gpsd", name + ".log")
    fixes, st = decode_bytes(log.read_bytes())
    n = {"timed": 0, "moved": 0, "untimed": [], "stale": []}
    for t in _tpvs(str(log) + ".chk"):
        j, stod = t["tpv"], t["stod"]
        if stod is None:
            continue  # a GSA/GSV: gpsd reports the cycle's time again
        if "time" not in j:
            n["untimed"].append((t, _fix_at(fixes, stod)))
            continue
        tod = dt.datetime.fromisoformat(j["time"][:-1])
        tod = tod.hour * 3600 + tod.minute * 60 + tod.second + tod.microsecond * 1e-6
        if abs(tod - stod) > 0.005:
            n["stale"].append((t, _fix_at(fixes, stod)))
            continue
        f = _fix_at(fixes, stod)
        want = _expected_t(j["time"])
        assert f.t_s == pytest.approx(want, abs=1e-3), (t, f)
        n["timed"] += 1
        n["moved"] += want != _iso_posix(j["time"])
    return fixes, st, n


def _window_dates(log):
    """RMC/ZDA dates the receiver sent inside [1999-08-22, pivot), read with the rule off."""
    reader = NmeaReader(rollover_pivot_ymd=None)
    msgs = reader.feed(log.read_bytes()) + reader.finish()
    return [m for m in msgs if m.kind in ("RMC", "ZDA") and m.date_ymd is not None
            and WEEK_1024 <= dt.date(*m.date_ymd) < PIVOT]


def test_coldboot_log_decodes_to_gpsd_times_plus_the_rollover():
    fixes, st, n = _compare("gp-320fw-2019-04-07-coldboot")
    # 1 TPV before the reboot, 1 from the GGA at 00:04:27, 17 dated 1999-08-22 by gpsd (measured)
    assert n["timed"] == 19 and n["moved"] == 17
    # the first cycles, before any date: no time in gpsd's TPVs, t_s None in our fixes
    assert len(n["untimed"]) == 2 and all(f.t_s is None for _, f in n["untimed"])
    # gpsd's stale TPVs follow the void RMCs whose time and date it ignores; ours are void fixes
    # with the trusted date carried forward (2019-04-06 for the receiver's 23:59 after reboot)
    assert len(n["stale"]) == 13
    for t, f in n["stale"]:
        assert t["after"].startswith("$GPRMC") and t["after"].split(",")[2] == "V"
        gpsd_day = dt.datetime.fromtimestamp(_expected_t(t["tpv"]["time"]), UTC).date()
        assert f.valid is False and abs((dt.date(*f.date_ymd) - gpsd_day).days) <= 1, (t, f)
    assert {f.date_ymd for f in fixes} == {None, (2019, 4, 6), (2019, 4, 7)}
    n_1999 = len(_window_dates(shared_path("gpsd", "gp-320fw-2019-04-07-coldboot.log")))
    assert n_1999 == 14
    assert st.warnings == {"gps_week_rollover": n_1999, "void_rmc_date": 8}
    assert st.rejected == {"bad_checksum": 33, "truncated": 9, "missing_checksum": 4}


def test_overflow_log_keeps_its_right_dates():
    fixes, st, n = _compare("gp-320fw-2019-04-06-overflow")
    assert n["timed"] == 26 and n["moved"] == 0 and n["stale"] == []
    # its first cycle (a GLL before the first RMC) has no date: no time in gpsd, t_s None here
    assert len(n["untimed"]) == 1 and n["untimed"][0][1].t_s is None
    assert {f.date_ymd for f in fixes if f.date_ymd} == {(2019, 4, 6)}
    assert st.warnings == {} and st.rejected == {}


def test_telit_april6_log_is_corrected():
    fixes, st, n = _compare("april6_2019")
    assert n["timed"] == 1 and n["moved"] == 1 and n["stale"] == []
    # The one difference from gpsd: its first dated RMC writes the year 1999 as "-1" ("2208-1",
    # as the Telit note in the log's header says).  gpsd rejects that date (a TPV without time);
    # we read it as 2000 - 1 = 1999, so the rollover rule gives the true 2019-04-07 as well.
    ((t, f),) = n["untimed"]
    assert ",2208-1," in t["after"]
    assert f.t_s == pytest.approx(_posix(2019, 4, 7, 0, 2, 31.099), abs=1e-3)
    assert [f.date_ymd for f in fixes] == [None, (2019, 4, 7), (2019, 4, 7)]
    assert st.warnings == {"gps_week_rollover": 2} and st.rejected == {}


def test_logs_without_rollover_decode_as_with_the_rule_off():
    # The rule changes a fix only where it counts a warning; every other real log decodes exactly
    # as it does with the rollover rule off, and no log but the coldboot one has a void RMC date
    # that disagrees with a trusted one.
    logs = sorted(shared_path("gpsd").glob("*.log")) + sorted(shared_path("pynmeagps").glob("*.log"))
    assert len(logs) >= 100
    moved, voided = set(), set()
    for log in logs:
        data = log.read_bytes()
        fixes, st = decode_bytes(data)
        if st.warnings.get("gps_week_rollover"):
            moved.add(log.stem)
        if st.warnings.get("void_rmc_date"):
            voided.add(log.stem)
        if log.stem not in moved:
            plain, st_plain = decode_bytes(data, rollover_pivot_ymd=None)
            assert plain == fixes and st_plain.as_dict() == st.as_dict(), log.name
    assert moved == {"april6_2019", "gp-320fw-2019-04-07-coldboot"}
    assert voided == {"gp-320fw-2019-04-07-coldboot"}


def test_stats_class_counts_warnings_by_reason():
    st = NmeaStats()
    NmeaReader(stats=st).feed(RMC_1999.encode())
    assert st.as_dict()["warnings"] == {"gps_week_rollover": 1}
