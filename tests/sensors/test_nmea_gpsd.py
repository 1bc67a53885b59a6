"""Our NMEA fixes against gpsd's own decoding (``../shared/data/gpsd/*.log.chk``) of ~80 real receivers.

Oracle.  Each ``.chk`` is the log echoed by gpsd with its JSON reports.  We take every TPV with
``mode >= 2`` that follows an echoed RMC/GGA/GNS/GLL sentence (before the next echoed line),
dedupe identical (time of day, lat, lon) reports, and look for one of our fixes within 5 ms in
time of day and 1e-6 deg in lat and lon.  A TPV without ``time`` (gpsd knows no date yet) is
keyed by the time field of the sentence it follows, read here by a plain split.

Measured (2026-12-14: 79 logs with a .chk, 69 of them with such TPVs, 1364 distinct TPVs):

* every log except ``bundg_zeus_9``: 1216 / 1216 distinct TPVs matched (100 %);
* ``bundg_zeus_9`` (a B&G chartplotter relaying sentences, not a receiver): 85 / 148.  Its GGA and
  GLL disagree about the same second: up to 09:47:43 its GLL rounds the position 1e-4 min
  (1.7e-6 deg) away from GGA's, and from 09:48:17 on its GLL carries the previous GGA's position
  under the next second's time (its RMC does the same).  gpsd reports each sentence's own
  position and time, mostly right after the GLL here; our fix of that second takes GGA's
  position (module docstring), so the two cannot agree.  All 63 misses are of this kind
  (``test_bundg_zeus_9_misses_are_seconds_where_its_gga_and_gll_disagree``);
* pooled over all logs: 1301 / 1364 = 95.4 % of the distinct TPVs, short of the 99 % goal only
  because of that one log.

Asserted: >= 99 % per TPV over all logs but bundg_zeus_9, >= 95 % pooled over all logs, the
explanation of every bundg_zeus_9 miss, and on the matched TPVs altMSL/altHAE after GGA (251
measured) and speed/track after RMC (391) to 1e-3.
"""

import json

import pytest

from conftest import shared_path
from hybridnav.sensors.nmea import NmeaReader, decode_bytes, iter_fixes

POS = ("RMC", "GGA", "GNS", "GLL")


def _sentence_tod(line):
    f = line.split("*")[0].split(",")
    t = f[5] if f[0][3:6] == "GLL" and len(f) > 5 else (f[1] if len(f) > 1 else "")
    try:
        return int(t[:2]) * 3600 + int(t[2:4]) * 60 + float(t[4:])
    except ValueError:
        return None


def _iso_tod(t):
    return int(t[11:13]) * 3600 + int(t[14:16]) * 60 + float(t[17:-1])


def oracle(chk_path):
    """Distinct gpsd TPVs (mode >= 2) reported right after an RMC/GGA/GNS/GLL sentence."""
    out, seen, last = [], set(), None
    with open(chk_path, encoding="latin-1") as fh:
        for ln in fh:
            ln = ln.rstrip("\r\n")
            if ln.startswith("{"):
                try:
                    j = json.loads(ln)
                except ValueError:
                    continue
                if (j.get("class") == "TPV" and j.get("mode", 0) >= 2 and last is not None
                        and "lat" in j and "lon" in j):
                    tod = _iso_tod(j["time"]) if "time" in j else _sentence_tod(last)
                    key = (None if tod is None else round(tod, 3), j["lat"], j["lon"])
                    if key not in seen:
                        seen.add(key)
                        out.append({"tod": tod, "lat": j["lat"], "lon": j["lon"], "time": j.get("time"),
                                    "after": last, "tpv": j})
            else:
                p = ln.rfind("$")
                last = ln[p:] if p >= 0 and ln[p + 3:p + 6] in POS else None
    return out


def _index(fixes):
    by = {}
    for f in fixes:
        if f.tod_s is not None and f.lat_deg is not None:
            by.setdefault(int(round(f.tod_s)), []).append(f)
    return by


def _find(by, tpv):
    tod = tpv["tod"]
    if tod is None:
        return None
    k = int(round(tod))
    for kk in (k - 1, k, k + 1):
        for f in by.get(kk, []):
            if (abs(f.tod_s - tod) <= 0.005 and abs(f.lat_deg - tpv["lat"]) <= 1e-6
                    and abs(f.lon_deg - tpv["lon"]) <= 1e-6):
                return f
    return None


def _logs(gpsd_dir):
    return sorted(p for p in gpsd_dir.glob("*.log") if (gpsd_dir / (p.name + ".chk")).exists())


@pytest.fixture(scope="module")
def gpsd_results():
    gpsd_dir = shared_path("gpsd")
    res = {}
    for log in _logs(gpsd_dir):
        fixes, stats = decode_bytes(log.read_bytes())  # must never raise
        orc = oracle(str(log) + ".chk")
        by = _index(fixes)
        res[log.stem] = {"fixes": fixes, "stats": stats, "oracle": orc,
                         "missed": [t for t in orc if _find(by, t) is None], "by": by}
    return res


def test_every_log_decodes_without_raising(gpsd_results):
    assert len(gpsd_results) >= 75
    with_tpv = [k for k, v in gpsd_results.items() if v["oracle"]]
    assert len(with_tpv) >= 60
    for name in with_tpv:
        assert gpsd_results[name]["fixes"], name


def test_pooled_match_rate_against_gpsd(gpsd_results):
    total = sum(len(v["oracle"]) for v in gpsd_results.values())
    missed = {k: v["missed"] for k, v in gpsd_results.items() if v["missed"]}
    assert total >= 1300
    other_total = sum(len(v["oracle"]) for k, v in gpsd_results.items() if k != "bundg_zeus_9")
    other_missed = sum(len(m) for k, m in missed.items() if k != "bundg_zeus_9")
    assert other_missed / other_total <= 0.01, {k: m[:3] for k, m in missed.items()}
    pooled = 1.0 - sum(len(m) for m in missed.values()) / total
    assert pooled >= 0.95  # 95.4 % measured, all misses in bundg_zeus_9 (module docstring)


def test_altitude_speed_track_agree_with_gpsd(gpsd_results):
    # On the matched TPVs: altMSL reported right after a GGA, speed and track right after an RMC
    n_alt = n_spd = 0
    for name, v in gpsd_results.items():
        for t in v["oracle"]:
            f = _find(v["by"], t)
            if f is None:
                continue
            j = t["tpv"]
            kind = t["after"][3:6]
            if kind == "GGA" and "altMSL" in j:
                n_alt += 1
                assert f.alt_msl_m == pytest.approx(j["altMSL"], abs=1e-3), (name, t)
                if "altHAE" in j and f.alt_hae_m is not None:
                    assert f.alt_hae_m == pytest.approx(j["altHAE"], abs=1e-3), (name, t)
            if kind == "RMC" and "speed" in j:
                n_spd += 1
                assert f.speed_mps == pytest.approx(j["speed"], abs=1e-3), (name, t)
                if "track" in j:
                    assert f.track_deg == pytest.approx(j["track"], abs=1e-3), (name, t)
    assert n_alt >= 200 and n_spd >= 350  # 251 and 391 measured


def _ddmm(v, hemi):
    d = v.index(".") - 2
    x = int(v[:d]) + float(v[d:]) / 60.0
    return -x if hemi in "SW" else x


def test_bundg_zeus_9_misses_are_seconds_where_its_gga_and_gll_disagree(gpsd_results):
    r = gpsd_results["bundg_zeus_9"]
    assert 50 <= len(r["missed"]) <= 70 and len(r["oracle"]) >= 140
    # the log's own GGA, RMC and GLL positions per time field, read here by a plain split
    pos = {"$GPGGA": {}, "$GPRMC": {}, "$GPGLL": {}}
    at = {"$GPGGA": 2, "$GPRMC": 3, "$GPGLL": 1}
    for ln in shared_path("gpsd", "bundg_zeus_9.log").read_text(encoding="latin-1").splitlines():
        f = ln.split("*")[0].split(",")
        if f[0] in pos:
            i = at[f[0]]
            pos[f[0]][_sentence_tod(ln)] = (_ddmm(f[i], f[i + 1]), _ddmm(f[i + 2], f[i + 3]))
    gga, rmc, gll = pos["$GPGGA"], pos["$GPRMC"], pos["$GPGLL"]
    by_tod = {round(f.tod_s, 3): f for f in r["fixes"] if f.tod_s is not None}
    without_gga = 0
    for t in r["missed"]:
        assert t["after"].startswith("$GPGLL"), t
        tod = t["tod"]
        # gpsd reported the GLL of that second ...
        assert abs(gll[tod][0] - t["lat"]) <= 1e-6 and abs(gll[tod][1] - t["lon"]) <= 1e-6
        # ... which disagrees with the GGA of the same second (RMC when that second has no
        # GGA), and that is the position of our fix
        ref = gga.get(tod)
        if ref is None:
            ref = rmc[tod]
            without_gga += 1
        assert max(abs(gll[tod][0] - ref[0]), abs(gll[tod][1] - ref[1])) > 1e-6
        ours = by_tod[round(tod, 3)]
        assert abs(ours.lat_deg - ref[0]) <= 1e-9 and abs(ours.lon_deg - ref[1]) <= 1e-9
    assert without_gga * 4 < len(r["missed"])  # 5 of the 63 seconds have no GGA (measured)


def test_firefly_ii_gga_with_bad_checksums(gpsd_results):
    # Firmware bug: GGA with an empty fix-quality field and a wrong checksum, every cycle.
    r = gpsd_results["firefly-II"]
    st = r["stats"]
    assert st.rejected == {"bad_checksum": 23} and st.decoded == {"RMC": 23, "ZDA": 23}
    assert len(r["fixes"]) == 23 and r["missed"] == []
    for f in r["fixes"]:
        assert f.sentences == "RMC+ZDA" and f.alt_msl_m is None and f.fix_quality == 1
        assert f.date_ymd == (2010, 7, 8)


def test_gp320fw_coldboot_truncated_and_bad_checksums(gpsd_results):
    r = gpsd_results["gp-320fw-2019-04-07-coldboot"]
    st = r["stats"]
    assert st.rejected == {"bad_checksum": 33, "truncated": 9, "missing_checksum": 4}
    assert r["missed"] == []
    fixes = r["fixes"]
    # "The RMC on data line 7 shows what one looks like with no date": the first cycles are undated
    assert fixes[0].t_s is None and fixes[0].date_ymd is None
    dates = [f.date_ymd for f in fixes if f.date_ymd is not None]
    # the receiver sends 2019-04-07, garbage dates (2006-12-16 ...) with status V after the reboot,
    # then 1999-08-22 (GPS week 1024).  The void RMCs' dates give way to the trusted 2019-04-07
    # and 1999-08-22 is moved 1024 weeks forward (tests/sensors/test_nmea_rollover.py).
    assert set(dates) == {(2019, 4, 6), (2019, 4, 7)} and dates[-1] == (2019, 4, 7)
    assert st.warnings == {"gps_week_rollover": 14, "void_rmc_date": 8}
    assert all(f.valid is False for f in fixes[2:])


def test_gp320fw_overflow_rollover_dates(gpsd_results):
    r = gpsd_results["gp-320fw-2019-04-06-overflow"]
    assert r["stats"].rejected == {} and r["missed"] == []
    timed = [t for t in r["oracle"] if t["time"]]
    assert timed
    by = r["by"]
    for t in timed:
        f = _find(by, t)
        if f.date_ymd is not None:
            assert "%04d-%02d-%02d" % f.date_ymd == t["time"][:10]


def test_tcp_torture_split_writes_and_delay_cookie(gpsd_results):
    path = shared_path("gpsd", "tcp-torture.log")
    data = path.read_bytes()
    r = gpsd_results["tcp-torture"]
    # the first data line is the tail of a sentence whose start was cut off
    assert r["stats"].rejected == {"truncated": 1} and r["missed"] == []
    (fix,) = r["fixes"]
    assert fix.sentences == "GGA+GSA+RMC" and fix.lat_deg == pytest.approx(20.628798667, abs=1e-9)
    # write boundaries at the cookies, and every other byte split, change nothing
    cuts = [i for i in range(len(data)) if data[i:i + 1] == b"|"]
    assert len(cuts) >= 5
    chunks = [data[a:b] for a, b in zip([0] + cuts, cuts + [len(data)])]
    assert list(iter_fixes(chunks)) == r["fixes"]
    assert list(iter_fixes(data[i:i + 7] for i in range(0, len(data), 7))) == r["fixes"]


def test_st_teseo_liv4f_doubled_starts_and_one_bad_gsv(gpsd_results):
    path = shared_path("gpsd", "st-teseo-liv4f.log")
    r = gpsd_results["st-teseo-liv4f"]
    st = r["stats"]
    assert st.rejected == {"bad_checksum": 1}
    assert st.ignored["doubled_start"] == path.read_bytes().count(b"$$")
    reader = NmeaReader()
    bad = [ln for ln in path.read_bytes().split(b"\n") if ln.strip()]
    reader.feed(b"\n".join(ln for ln in bad if b"GSV" in ln) + b"\n")
    assert reader.stats.rejected == {"bad_checksum": 1}  # the bad one is a GSV ("Sample-Notes")
    assert r["missed"] == [] and len(r["fixes"]) == 12
    for f in r["fixes"]:
        assert f.sigma_north_m is not None and f.talker == "GN" and "GST" in f.sentences


def test_strict_mode_raises_where_streaming_counted_a_rejection(gpsd_results):
    # strict mode raises exactly where streaming mode counted a rejection, with a line number
    from hybridnav.sensors.nmea import NmeaError

    gpsd_dir = shared_path("gpsd")
    for name in ("firefly-II", "gp-320fw-2019-04-07-coldboot", "ublox-lea-5h"):
        data = (gpsd_dir / (name + ".log")).read_bytes()
        rej = sum(gpsd_results[name]["stats"].rejected.values())
        if rej:
            with pytest.raises(NmeaError) as e:
                decode_bytes(data, strict=True)
            assert e.value.line_no >= 1 and e.value.reason in gpsd_results[name]["stats"].rejected
        else:
            decode_bytes(data, strict=True)
