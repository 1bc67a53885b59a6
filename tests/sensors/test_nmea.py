"""Unit tests of sensors/nmea.py on sentences built here.

Independent references: checksums by a plain per-byte XOR loop (``_xor``), coordinates
worked out by hand from degrees + decimal minutes, POSIX times from ``datetime``, and
pynmeagps parsing our writer's output.  The classic NMEA 0183 reference sentences
(``$GPGGA,123519,...*47`` etc., published with their checksums) stand in for the seed's
examples, which THESIS.md section 3 describes but does not print in full.
"""

import datetime
import functools
import math
import operator
import random

import pytest

from hybridnav.sensors.nmea import (
    FixAssembler, NmeaError, NmeaReader, NmeaStats, checksum, decode_bytes, format_sentence,
    gga_sentence, iter_fixes, rmc_sentence,
)
from hybridnav.sensors.records import GnssFix

KN = 1852.0 / 3600.0


def _xor(body):
    return functools.reduce(operator.xor, body.encode("ascii"), 0)


def mk(body, lower=False):
    """A sentence with its checksum from the independent reference loop."""
    cs = "%02X" % _xor(body)
    return "$%s*%s\r\n" % (body, cs.lower() if lower else cs)


def feed(text, **kw):
    r = NmeaReader(**kw)
    data = text.encode("latin-1") if isinstance(text, str) else text
    return r.feed(data) + r.finish(), r.stats


def posix(y, mo, d, tod_s):
    dt = datetime.datetime(y, mo, d, tzinfo=datetime.timezone.utc)
    return dt.timestamp() + tod_s


GGA_REF = "$GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,*47\r\n"
RMC_REF = "$GPRMC,123519,A,4807.038,N,01131.000,E,022.4,084.4,230394,003.1,W*6A\r\n"
GSA_REF = "$GPGSA,A,3,04,05,,09,12,,,24,,,,,2.5,1.3,2.1*39\r\n"
VTG_REF = "$GPVTG,054.7,T,034.4,M,005.5,N,010.2,K*48\r\n"
GLL_REF = "$GPGLL,4916.45,N,12311.12,W,225444,A,*1D\r\n"


# --------------------------------------------------------------------- checksum

def test_checksum_matches_reference_loop_on_published_examples():
    for s in (GGA_REF, RMC_REF, GSA_REF, VTG_REF, GLL_REF):
        body = s[1:s.index("*")]
        assert checksum(body) == _xor(body) == int(s[s.index("*") + 1:s.index("*") + 3], 16)
    rng = random.Random(1)
    for n in range(0, 200):
        body = "".join(chr(rng.randrange(32, 127)) for _ in range(n)).replace("*", "").replace("$", "")
        assert checksum(body) == _xor(body)
        assert checksum(body.encode()) == _xor(body)


def test_upper_and_lower_case_checksums_accepted():
    body = "GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,"
    msgs, st = feed(mk(body) + mk(body.replace("123519", "123520"), lower=True))
    assert [m.tod_s for m in msgs] == [12 * 3600 + 35 * 60 + 19, 12 * 3600 + 35 * 60 + 20]
    assert st.rejected == {}


def test_seed_gga_typo_fails_checksum():
    # THESIS.md section 3: "$GPGBA,...*6D" only matches as GPGGA.  Same construction here.
    good = mk("GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,48.0,M,,")
    typo = "$GPGBA" + good[6:]
    msgs, st = feed(typo)
    assert msgs == [] and st.rejected == {"bad_checksum": 1}
    # a comma lost in transcription also breaks the checksum
    lost = GSA_REF.replace(",,,24", ",,24")
    msgs, st = feed(lost)
    assert msgs == [] and st.rejected == {"bad_checksum": 1}


# --------------------------------------------------------------------- decoders

def test_gga_field_by_field():
    (m,), st = feed(GGA_REF)
    assert (m.talker, m.kind, m.line_no) == ("GP", "GGA", 1)
    assert m.tod_s == 45319.0
    assert m.lat_deg == pytest.approx(48 + 7.038 / 60, abs=1e-12)
    assert m.lon_deg == pytest.approx(11 + 31.0 / 60, abs=1e-12)
    assert (m.fix_quality, m.num_sats, m.hdop, m.alt_msl_m, m.geoid_sep_m) == (1, 8, 0.9, 545.4, 46.9)
    assert m.dgps_age_s is None and m.dgps_station is None
    assert m.raw(0) == "123519" and m.raw(99) == ""
    assert st.decoded == {"GGA": 1} and st.sentences == 1


def test_rmc_field_by_field_knots_and_west_variation():
    (m,), _ = feed(RMC_REF)
    assert m.kind == "RMC" and m.status_valid is True
    assert m.speed_mps == pytest.approx(22.4 * 0.514444, rel=1e-5)  # knots, not miles per hour
    assert m.track_deg == 84.4 and m.date_ymd == (1994, 3, 23)
    assert m.mag_var_deg == -3.1 and m.mode is None


def test_gns_gll_vtg_gsa_gst_zda_fields():
    gns = mk("GNGNS,103607.00,5327.03942,N,00214.42462,W,AANN,06,5.88,56.0,48.5,,,V")
    gst = mk("GPGST,172814.0,0.006,0.023,0.020,273.6,0.023,0.020,0.031")
    zda = mk("GPZDA,201530.00,04,07,2002,00,00")
    msgs, st = feed(gns + GLL_REF + VTG_REF + GSA_REF + gst + zda)
    g, l, v, a, s, z = msgs
    assert (g.kind, g.talker, g.mode, g.num_sats, g.hdop, g.alt_msl_m, g.geoid_sep_m) == \
        ("GNS", "GN", "AANN", 6, 5.88, 56.0, 48.5)
    assert g.lat_deg == pytest.approx(53 + 27.03942 / 60, abs=1e-12)
    assert g.lon_deg == pytest.approx(-(2 + 14.42462 / 60), abs=1e-12)
    assert g.nav_status == "V"
    assert l.lat_deg == pytest.approx(49 + 16.45 / 60) and l.lon_deg == pytest.approx(-(123 + 11.12 / 60))
    assert l.tod_s == 22 * 3600 + 54 * 60 + 44 and l.status_valid is True and l.mode is None
    assert v.track_deg == 54.7 and v.track_mag_deg == 34.4
    assert v.speed_mps == pytest.approx(5.5 * KN, rel=1e-12)
    assert a.fix_type == 3 and a.sat_ids == ["04", "05", "09", "12", "24"]
    assert (a.pdop, a.hdop, a.vdop, a.system_id) == (2.5, 1.3, 2.1, None)
    assert s.tod_s == 17 * 3600 + 28 * 60 + 14 and s.rms_m == 0.006
    assert (s.sigma_lat_m, s.sigma_lon_m, s.sigma_alt_m) == (0.023, 0.020, 0.031)
    assert z.date_ymd == (2002, 7, 4) and z.tod_s == 20 * 3600 + 15 * 60 + 30
    assert st.rejected == {} and st.ignored == {}


def test_vtg_nmea15_and_kmh_only():
    (v1,), _ = feed(mk("GPVTG,054.7,034.4,005.5,010.2"))
    assert v1.track_deg == 54.7 and v1.speed_mps == pytest.approx(5.5 * KN)
    (v2,), _ = feed(mk("GPVTG,,T,,M,,N,36.0,K,A"))
    assert v2.track_deg is None and v2.speed_mps == pytest.approx(10.0) and v2.mode == "A"


def test_empty_fields_are_none():
    (r, g), st = feed(mk("GPRMC,,V,,,,,,,,,,N") + mk("GPGGA,,,,,,0,,,,,,,,"))
    for name in ("tod_s", "lat_deg", "lon_deg", "speed_mps", "track_deg", "date_ymd", "mag_var_deg"):
        assert getattr(r, name) is None, name
    assert r.status_valid is False and r.mode == "N"
    for name in ("tod_s", "lat_deg", "lon_deg", "num_sats", "hdop", "alt_msl_m", "geoid_sep_m"):
        assert getattr(g, name) is None, name
    assert g.fix_quality == 0


def test_decimal_minutes_precision():
    # 12 decimals of minutes: the degree part is split off as text, the result keeps ~1e-15 deg
    (m,), _ = feed(mk("GNGGA,000000.000,8959.999999999999,S,17959.999999999999,W,4,12,0.5,1.0,M,2.0,M,,"))
    assert m.lat_deg == pytest.approx(-(89 + 59.999999999999 / 60), abs=1e-13)
    assert m.lon_deg == pytest.approx(-(179 + 59.999999999999 / 60), abs=1e-13)
    (m,), _ = feed(mk("GNGGA,235959.999,0000.0000001,N,00000.0000001,E,1,12,0.5,1.0,M,2.0,M,,"))
    assert m.lat_deg == pytest.approx(1e-7 / 60, rel=1e-9) and m.tod_s == pytest.approx(86399.999, abs=1e-9)


@pytest.mark.parametrize("body, reason", [
    ("GPRMC,123519,A,4807.038,N,01131.000,E,X.4,084.4,230394,003.1,W", "bad_field:RMC.speed"),
    ("GPRMC,126519,A,4807.038,N,01131.000,E,022.4,084.4,230394,003.1,W", "bad_field:RMC.time"),
    ("GPRMC,123519,A,4807.038,N,01131.000,E,022.4,084.4,231394,003.1,W", "bad_field:RMC.date"),
    ("GPGGA,123519,4867.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,", "bad_field:GGA.lat"),
    ("GPGGA,123519,4807.038,X,01131.000,E,1,08,0.9,545.4,M,46.9,M,,", "bad_field:GGA.lat_hemi"),
    ("GPGGA,123519,4807.038,N,-1131.000,E,1,08,0.9,545.4,M,46.9,M,,", "bad_field:GGA.lon"),
    ("GPGGA,123519,4807.038,N,01131.000,E,Q,08,0.9,545.4,M,46.9,M,,", "bad_field:GGA.quality"),
    ("GPGGA,123519,4807.038,N", "bad_field:GGA.alt"),
    ("GP?GA,123519", "bad_address"),
])
def test_bad_fields_rejected_by_name(body, reason):
    msgs, st = feed(mk(body))
    assert msgs == [] and st.rejected == {reason: 1} and st.sentences == 0
    with pytest.raises(NmeaError) as e:
        feed("$GPTXT,01,01,02,x*" + "%02X" % _xor("GPTXT,01,01,02,x") + "\r\n" + mk(body), strict=True)
    assert e.value.reason == reason and e.value.line_no == 2 and body in e.value.text


# --------------------------------------------------------------------- framing and counting

def test_every_talker_accepted():
    body = "GGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,"
    talkers = ["GP", "GN", "GL", "GA", "GB", "BD", "GQ", "QZ", "GI", "U1"]
    msgs, st = feed("".join(mk(t + body) for t in talkers))
    assert [m.talker for m in msgs] == talkers and st.rejected == {}


def test_ignored_and_rejected_reasons():
    gsv = mk("GPGSV,2,1,08,01,40,083,46,02,17,308,41,12,07,344,39,14,22,228,45")
    pubx = mk("PUBX,00,081350.00,4717.113210,N,00833.915187,E,546.589,G3,2.1,2.0,0.007,77.52,0.007,,0.92,1.19,0.77,9,0,0")
    ais = "!AIVDM,1,1,,A,13aEOK?P00PD2wVMdLDRhgvL289?,0*26\r\n"
    text = ("# a comment\r\n" + gsv + pubx + ais + "\r\n" + "hello world\r\n"
            + GGA_REF[:-6] + "\r\n"                      # no *HH
            + GGA_REF[:-4] + "ZZ\r\n"                    # non-hex
            + GGA_REF.replace("545.4", "545.5")          # bad checksum
            + "$GPGGA,123519,48$GPGSA,A,3*3F\r\n"        # cut by a new '$' (and a bad GSA)
            + "$\r\n"                                    # bare '$'
            + "$$" + GGA_REF[1:]                         # doubled start: still decoded
            + ",M,46.9,M,,*47\r\n")                      # tail of a sentence that lost its start
    msgs, st = feed(text)
    assert [m.kind for m in msgs] == ["GGA"]
    assert st.ignored == {"comment": 1, "unsupported:GSV": 1, "proprietary": 1, "encapsulated": 1,
                          "blank": 1, "text": 1, "doubled_start": 1}
    assert st.rejected == {"missing_checksum": 1, "non_hex_checksum": 1, "bad_checksum": 2,
                           "truncated": 3}
    assert st.lines == 13 and st.sentences == 4  # GSV, PUBX, AIVDM, GGA
    assert st.warnings == {"too_long": 1}  # the PUBX line is 117 characters


def test_too_long_warned_but_decoded():
    body = "GNGGA,123519.000,4807.0380000000,N,01131.0000000000,E,4,32,0.55,545.4321,M,46.9123,M,1.5,0123"
    assert len(body) + 6 > 82
    (m,), st = feed(mk(body))
    assert st.warnings == {"too_long": 1} and m.dgps_station == "0123" and m.dgps_age_s == 1.5
    body82 = "GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,"
    body82 += "0" * (82 - 6 - len(body82))
    (_m,), st = feed(mk(body82))
    assert st.warnings == {}  # exactly 82 characters is legal


def test_resync_after_binary_and_garbage():
    rng = random.Random(7)
    blob = bytes(rng.randrange(256) for _ in range(3000))
    # a UBX-like frame holding '$', '*', CR LF and a bogus sentence start
    ubx = b"\xb5b\x01\x07\x5c\x00$GPGGA,12*\r\n\x00$\x01*\xff\n"
    data = (b"\x00\x01junk" + blob + GGA_REF.encode() + ubx + b"$" + RMC_REF.encode()
            + blob[:500] + b"\r\n" + RMC_REF.encode())
    msgs, st = feed(data)
    assert [m.kind for m in msgs] == ["GGA", "RMC", "RMC"]
    assert st.rejected == {}  # binary noise is ignored, never a rejected "sentence"
    assert st.ignored["binary"] >= 3


def test_streaming_byte_by_byte_equals_whole():
    text = (GGA_REF + "garbage\r\n" + RMC_REF + GSA_REF + "\x00\x01$\xb5\r\n" + VTG_REF).encode()
    whole, st1 = feed(text)
    r = NmeaReader()
    parts = []
    for i in range(len(text)):
        parts += r.feed(text[i:i + 1])
    parts += r.finish()
    assert [m.as_dict() for m in parts] == [m.as_dict() for m in whole]
    assert r.stats.as_dict() == st1.as_dict()


def test_finish_decodes_valid_tail_and_counts_truncated():
    r = NmeaReader()
    assert r.feed(GGA_REF.encode() + RMC_REF[:-2].encode()) != []
    (m,) = r.finish()
    assert m.kind == "RMC"
    r = NmeaReader()
    r.feed(GGA_REF.encode() + RMC_REF[:40].encode())
    assert r.finish() == [] and r.stats.rejected == {"truncated": 1}
    with pytest.raises(NmeaError) as e:
        r = NmeaReader(strict=True)
        r.feed(GGA_REF.encode() + RMC_REF[:40].encode())
        r.finish()
    assert (e.value.line_no, e.value.reason) == (2, "truncated")


def test_strict_mode_raises_with_line_number_streaming_never_raises():
    text = GGA_REF + "# c\r\n" + GSA_REF + RMC_REF.replace("*6A", "*6B")
    with pytest.raises(NmeaError) as e:
        feed(text, strict=True)
    assert isinstance(e.value, ValueError)
    assert (e.value.line_no, e.value.reason) == (4, "bad_checksum") and "GPRMC" in e.value.text
    assert "line 4" in str(e.value)
    msgs, st = feed(text)
    assert len(msgs) == 2 and st.rejected == {"bad_checksum": 1}


def test_shared_stats_object():
    st = NmeaStats()
    fixes = list(iter_fixes([GGA_REF.encode(), RMC_REF.encode()], stats=st))
    assert len(fixes) == 1 and st.decoded == {"GGA": 1, "RMC": 1}


def test_delay_cookie_removed():
    line = GGA_REF.replace("123519", "12|35|19").replace("4807", "48|07")
    msgs, st = feed("# Delay-Cookie: | 0.01\r\n" + line)
    assert len(msgs) == 1 and msgs[0].tod_s == 45319.0 and st.ignored == {"comment": 1}
    msgs, st = feed(line)  # without the header the '|' are data: checksum fails
    assert msgs == [] and st.rejected == {"bad_checksum": 1}
    # a second copy of the header is read intact (the cookie is not applied to comments),
    # and a header naming a character that occurs in sentences is not honoured
    msgs, st = feed(("# Delay-Cookie: | 0.01\r\n" + line) * 2 + "# Delay-Cookie: 0 0.01\r\n" + GGA_REF)
    assert len(msgs) == 3 and st.rejected == {}
    msgs, st = feed("# Delay-Cookie: , 0.01\r\n" + GGA_REF)
    assert len(msgs) == 1 and st.rejected == {}


# --------------------------------------------------------------------- fix assembly

def cycle(tod, lat_min, date="230394", gga_first=False, talker="GP"):
    hh, rem = divmod(tod, 3600)
    mm, ss = divmod(rem, 60)
    t = "%02d%02d%02d.00" % (hh, mm, ss)
    lat = "48%07.4f" % lat_min
    gga = mk("%sGGA,%s,%s,N,01131.0000,E,1,08,0.9,545.4,M,46.9,M,," % (talker, t, lat))
    rmc = mk("%sRMC,%s,A,%s,N,01131.0000,E,010.0,090.0,%s,,,A" % (talker, t, lat, date))
    return gga + rmc if gga_first else rmc + gga


def test_rmc_gga_fix_all_fields():
    gst = mk("GPGST,123519,0.006,0.023,0.020,273.6,0.5,0.4,0.9")
    fixes, st = decode_bytes((RMC_REF + GGA_REF + GSA_REF + gst).encode())
    (f,) = fixes
    assert isinstance(f, GnssFix)
    assert f.tod_s == 45319.0 and f.date_ymd == (1994, 3, 23)
    assert f.t_s == posix(1994, 3, 23, 45319.0)
    assert f.lat_deg == pytest.approx(48.1173) and f.lon_deg == pytest.approx(11.516666666666667)
    assert f.alt_msl_m == 545.4 and f.geoid_sep_m == 46.9
    assert f.alt_hae_m == pytest.approx(545.4 + 46.9)  # ellipsoidal = MSL + geoid separation
    assert f.speed_mps == pytest.approx(22.4 * KN)
    assert f.vel_north_mps == pytest.approx(22.4 * KN * math.cos(math.radians(84.4)))
    assert f.vel_east_mps == pytest.approx(22.4 * KN * math.sin(math.radians(84.4)))
    assert f.vel_down_mps is None
    assert (f.fix_quality, f.valid, f.num_sats, f.hdop, f.pdop, f.vdop) == (1, True, 8, 0.9, 2.5, 2.1)
    assert (f.sigma_north_m, f.sigma_east_m, f.sigma_down_m) == (0.5, 0.4, 0.9)
    assert f.mag_var_deg == -3.1 and f.talker == "GP" and f.sentences == "RMC+GGA+GSA+GST"


def test_gga_first_receiver_thesis_mispairs_time_does_not():
    text = "".join(cycle(t, 7.0 + i, gga_first=True) for i, t in enumerate((100, 101, 102, 103)))
    by_time, _ = decode_bytes(text.encode())
    assert [f.tod_s for f in by_time] == [100, 101, 102, 103]
    assert [round((f.lat_deg - 48) * 60, 6) for f in by_time] == [7.0, 8.0, 9.0, 10.0]
    assert all(f.sentences == "GGA+RMC" for f in by_time)
    thesis, _ = decode_bytes(text.encode(), pairing="thesis")
    # state 0 drops the first GGA; RMC(t) is then completed by GGA(t+1): one second off
    assert [f.tod_s for f in thesis] == [100, 101, 102]
    assert [round((f.lat_deg - 48) * 60, 6) for f in thesis] == [8.0, 9.0, 10.0]


def test_thesis_pairing_rmc_first_any_talker_and_checksums():
    text = cycle(100, 1.0, talker="GN") + cycle(101, 2.0, talker="GN")
    fixes, _ = decode_bytes(text.encode(), pairing="thesis")
    assert [(f.tod_s, f.talker, f.sentences) for f in fixes] == [(100, "GN", "RMC+GGA"), (101, "GN", "RMC+GGA")]
    assert fixes[0].date_ymd == (1994, 3, 23) and fixes[0].alt_msl_m == 545.4
    # a newer RMC replaces the pending one; a GGA with a bad checksum completes nothing
    broken = cycle(100, 1.0).split("\r\n")
    rmc2 = cycle(101, 2.0).split("\r\n")[0]
    bad_gga = broken[1][:-1] + ("0" if broken[1][-1] != "0" else "1")
    text = broken[0] + "\r\n" + rmc2 + "\r\n" + bad_gga + "\r\n" + cycle(102, 3.0)
    fixes, st = decode_bytes(text.encode(), pairing="thesis")
    assert [f.tod_s for f in fixes] == [102] and st.rejected == {"bad_checksum": 1}
    with pytest.raises(ValueError):
        FixAssembler(pairing="bogus")


def test_single_sentence_cycles_give_fixes_with_missing_fields_none():
    gll = mk("GPGLL,4807.0380,N,01131.0000,E,123520.00,A,A")
    gns = mk("GNGNS,123521.00,4807.0380,N,01131.0000,E,DA,10,0.8,545.4,46.9,,,S")
    fixes, _ = decode_bytes((RMC_REF + mk("GPGGA,123522,4807.038,N,01131.000,E,2,08,0.9,545.4,M,,M,,")
                             + gll + gns).encode())
    kinds = [f.sentences for f in fixes]
    assert kinds == ["RMC", "GGA", "GLL", "GNS"]
    rmc, gga, gll_f, gns_f = fixes
    assert rmc.alt_msl_m is None and rmc.num_sats is None and rmc.fix_quality == 1
    assert gga.speed_mps is None and gga.geoid_sep_m is None and gga.alt_hae_m is None
    assert gga.fix_quality == 2
    assert gll_f.alt_msl_m is None and gll_f.fix_quality == 1 and gll_f.valid is True
    assert gns_f.fix_quality == 2 and gns_f.alt_hae_m == pytest.approx(592.3)  # best of D, A
    # the date found in the RMC is carried forward to the undated cycles
    assert [f.date_ymd for f in fixes] == [(1994, 3, 23)] * 4
    assert gns_f.t_s == posix(1994, 3, 23, 45321.0)


@pytest.mark.parametrize("letter, quality", [("A", 1), ("D", 2), ("R", 4), ("F", 5), ("E", 6),
                                              ("M", 7), ("S", 8), ("N", 0)])
def test_rmc_mode_letter_quality(letter, quality):
    fixes, _ = decode_bytes(mk("GPRMC,000001,A,4807.038,N,01131.000,E,0,0,010125,,,%s" % letter).encode())
    assert fixes[0].fix_quality == quality and fixes[0].valid is (quality != 0)


def test_no_fix_status_v_and_quality_0():
    fixes, _ = decode_bytes((mk("GPRMC,000001,V,,,,,,,010125,,,N") + mk("GPGGA,000001,,,,,0,00,99.9,,,,,,")
                             + mk("GPRMC,000002,V,4807.038,N,01131.000,E,0,0,010125,,")
                             + mk("GPGGA,000003,4807.038,N,01131.000,E,0,00,,,,,,,")).encode())
    assert [f.valid for f in fixes] == [False, False, False]
    assert fixes[0].lat_deg is None and fixes[0].fix_quality == 0 and fixes[0].t_s == posix(2025, 1, 1, 1)
    assert fixes[1].fix_quality == 0 and fixes[1].lat_deg == pytest.approx(48.1173)
    assert fixes[2].fix_quality == 0
    # untimed no-fix RMCs (cold start) still make one fix each
    fixes, _ = decode_bytes((mk("GPRMC,,V,,,,,,,,,,N") * 3).encode())
    assert len(fixes) == 3 and all(f.tod_s is None and f.t_s is None and not f.valid for f in fixes)


def test_missing_date_then_date():
    text = (mk("GPGGA,235958,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,")
            + cycle(86399, 7.0, date="311224"))
    fixes, _ = decode_bytes(text.encode())
    assert fixes[0].t_s is None and fixes[0].date_ymd is None and fixes[0].tod_s == 86398
    assert fixes[1].t_s == posix(2024, 12, 31, 86399)


def test_midnight_rollover_carries_date_forward():
    text = cycle(86398, 1.0, date="311224") + "".join(
        mk("GPGGA,%s,4807.0000,N,01131.0000,E,1,08,0.9,545.4,M,46.9,M,," % t)
        for t in ("235959.00", "000000.00", "000001.50"))
    fixes, _ = decode_bytes(text.encode())
    assert [f.date_ymd for f in fixes] == [(2024, 12, 31), (2024, 12, 31), (2025, 1, 1), (2025, 1, 1)]
    ts = [f.t_s for f in fixes]
    assert ts[0] == posix(2024, 12, 31, 86398)
    assert [b - a for a, b in zip(ts, ts[1:])] == [1.0, 1.0, 1.5]
    # leap year: 28 Feb -> 29 Feb
    text = cycle(86399, 1.0, date="280224") + mk("GPGGA,000000,4807.0,N,01131.0,E,1,08,0.9,1,M,1,M,,")
    fixes, _ = decode_bytes(text.encode())
    assert fixes[1].date_ymd == (2024, 2, 29) and fixes[1].t_s == posix(2024, 2, 29, 0)


def test_zda_gives_the_date():
    text = mk("GPZDA,120000.00,29,02,2032,00,00") + mk("GPGGA,120000,4807.038,N,01131.000,E,1,08,0.9,1,M,2,M,,")
    (f,), _ = decode_bytes(text.encode())
    assert f.date_ymd == (2032, 2, 29) and f.t_s == posix(2032, 2, 29, 43200) and f.sentences == "ZDA+GGA"


def test_push_returns_fix_on_next_cycle_and_flush():
    msgs, _ = feed(cycle(10, 1.0) + cycle(11, 2.0))
    asm = FixAssembler()
    counts = [len(asm.push(m)) for m in msgs]
    assert counts == [0, 0, 1, 0]
    (last,) = asm.flush()
    assert last.tod_s == 11 and asm.flush() == []


# --------------------------------------------------------------------- writer

def test_format_sentence():
    s = format_sentence("GP", "GGA", ["123519", "4807.038", "N", "01131.000", "E", "1", "08", "0.9",
                                      "545.4", "M", "46.9", "M", None, ""])
    assert s == GGA_REF


def _random_fix(rng):
    return GnssFix(
        tod_s=rng.randrange(86400000) / 1000.0, date_ymd=(rng.randrange(1980, 2080), rng.randrange(1, 13),
                                                          rng.randrange(1, 29)),
        lat_deg=rng.uniform(-90, 90), lon_deg=rng.uniform(-180, 180),
        alt_msl_m=rng.uniform(-100, 9000), geoid_sep_m=rng.uniform(-100, 100),
        speed_mps=rng.uniform(0, 300), track_deg=rng.uniform(0, 359.99), fix_quality=rng.choice([1, 2, 4, 5]),
        valid=True, num_sats=rng.randrange(4, 40), hdop=round(rng.uniform(0.5, 9), 2),
        mag_var_deg=round(rng.uniform(-20, 20), 1))


def test_writer_reader_round_trip():
    rng = random.Random(42)
    for _ in range(300):
        fix = _random_fix(rng)
        text = rmc_sentence(fix, talker="GN") + gga_sentence(fix, talker="GN")
        for line in text.split("\r\n")[:-1]:
            assert _xor(line[1:line.index("*")]) == int(line[-2:], 16)
        # rule off: a date in [1999-08-22, 2000-01-01) would be read 1024 weeks later
        (out,), st = decode_bytes(text.encode(), rollover_pivot_ymd=None)
        assert st.rejected == {} and out.sentences == "RMC+GGA" and out.talker == "GN"
        assert abs(out.lat_deg - fix.lat_deg) < 1e-9 and abs(out.lon_deg - fix.lon_deg) < 1e-9
        assert out.tod_s == pytest.approx(fix.tod_s, abs=1e-9) and out.date_ymd == fix.date_ymd
        assert out.alt_msl_m == pytest.approx(fix.alt_msl_m, abs=5e-4)
        assert out.alt_hae_m == pytest.approx(fix.alt_msl_m + fix.geoid_sep_m, abs=1e-3)
        assert out.speed_mps == pytest.approx(fix.speed_mps, abs=5e-4 * KN)
        assert out.track_deg == pytest.approx(fix.track_deg, abs=5e-3)
        assert (out.fix_quality, out.num_sats, out.hdop, out.mag_var_deg, out.valid) == \
            (fix.fix_quality, fix.num_sats, fix.hdop, fix.mag_var_deg, True)


def test_writer_edge_values_and_pynmeagps_reads_it():
    pynmeagps = pytest.importorskip("pynmeagps")
    # minutes that round up to 60 must carry into the degrees; a time that rounds up to
    # 24:00:00 is clamped to 23:59:59.999 so that it keeps its date
    fix = GnssFix(tod_s=86399.9996, date_ymd=(2025, 1, 1), lat_deg=-(10 + 59.99999999 / 60),
                  lon_deg=179.9999999999, alt_msl_m=12.0, geoid_sep_m=-3.0, speed_mps=1.0,
                  track_deg=0.0, fix_quality=4, valid=True, num_sats=9, hdop=0.7)
    rmc = rmc_sentence(fix)
    gga = gga_sentence(fix)
    assert ",1100.0000000,S," in rmc and ",18000.0000000,E," in gga and gga.startswith("$GPGGA,235959.999,")
    for s in (rmc, gga):
        msg = pynmeagps.NMEAReader.parse(s.encode())
        assert msg.lat == pytest.approx(-11.0, abs=1e-9) and msg.lon == pytest.approx(180.0, abs=1e-9)
    msg = pynmeagps.NMEAReader.parse(gga.encode())
    assert msg.quality == 4 and msg.alt == 12.0 and msg.sep == -3.0
    rng = random.Random(5)
    for _ in range(50):
        f = _random_fix(rng)
        msg = pynmeagps.NMEAReader.parse(rmc_sentence(f).encode())
        assert msg.lat == pytest.approx(f.lat_deg, abs=1e-8) and msg.lon == pytest.approx(f.lon_deg, abs=1e-8)
        assert msg.spd * KN == pytest.approx(f.speed_mps, abs=1e-3)
    nofix = GnssFix(tod_s=5.0, valid=False)
    assert rmc_sentence(nofix).startswith("$GPRMC,000005.000,V,,,,,,,,,,N*")
    assert gga_sentence(nofix).startswith("$GPGGA,000005.000,,,,,0,,,,,,,,*")


# --------------------------------------------------------------------- real-receiver quirks

def test_cr_only_line_ends_and_bounded_buffer():
    text = (GGA_REF.replace("\r\n", "\r") + RMC_REF.replace("\r\n", "\r")) * 200  # no LF at all
    r = NmeaReader()
    msgs = []
    data = text.encode()
    for i in range(0, len(data), 1000):
        msgs += r.feed(data[i:i + 1000])
        assert len(r._tail) <= 4096 + 1000
    msgs += r.finish()
    assert [m.kind for m in msgs] == ["GGA", "RMC"] * 200 and r.stats.rejected == {}
    # a long binary run without any LF is dropped as binary, not buffered for ever
    rng = random.Random(3)
    blob = bytes(rng.randrange(256) for _ in range(50000)).replace(b"\n", b"")
    r = NmeaReader()
    for i in range(0, len(blob), 512):
        r.feed(blob[i:i + 512])
        assert len(r._tail) <= 4096 + 512
    assert r.feed(b"\n" + GGA_REF.encode())[0].kind == "GGA"


def test_lenient_real_receiver_quirks():
    # MTK no-fix placeholder 8960.000000 (60 minutes), eXplorist GLL status "N",
    # Motorola magnetic variation "0,N", iTrek GSA cut after the fix type
    msgs, st = feed(mk("GPRMC,235946.005,V,8960.000000,N,00000.000000,E,0.000,0.00,050180,,,N")
                    + mk("GPGLL,3728.0549,N,12213.8639,W,014413.076,N,V")
                    + mk("GPRMC,212607.891,V,,,,,,,181207,0,N")
                    + "$GPGSA,A,1,,,*32\r\n".replace("*32", "*%02X" % _xor("GPGSA,A,1,,,")))
    assert st.rejected == {}
    rmc, gll, rmc2, gsa = msgs
    assert rmc.lat_deg == 90.0 and rmc.status_valid is False and rmc.date_ymd == (1980, 1, 5)
    assert gll.status_valid is False and gll.mode == "V"
    assert rmc2.mag_var_deg is None and rmc2.date_ymd == (2007, 12, 18)
    assert gsa.fix_type == 1 and gsa.pdop is None and gsa.sat_ids == []


def test_module_is_portable():
    import ast
    from pathlib import Path

    import hybridnav.sensors.nmea as mod

    tree = ast.parse(Path(mod.__file__).read_text())
    imported = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            imported |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            imported.add(node.module)
    assert imported <= {"math", "hybridnav.core.constants", "hybridnav.sensors.records"}, imported


def test_raw_mode_returns_undecoded_sentences_and_assembler_ignores_them():
    gsv = mk("GPGSV,2,1,08,01,40,083,46,02,17,308,41,12,07,344,39,14,22,228,45")
    pubx = mk("PUBX,00,081350.00")
    msgs, st = feed(GGA_REF + gsv + pubx + RMC_REF, raw=True)
    assert [(m.talker, m.kind) for m in msgs] == [("GP", "GGA"), ("GP", "GSV"), ("P", "UBX"), ("GP", "RMC")]
    assert msgs[1].fields[:3] == ["2", "1", "08"] and msgs[1].raw(3) == "01"
    assert st.ignored == {"unsupported:GSV": 1, "proprietary": 1}
    asm = FixAssembler()
    fixes = [f for m in msgs for f in asm.push(m)] + asm.flush()
    assert [f.sentences for f in fixes] == ["GGA+RMC"]


def test_time_pairing_at_the_coarser_resolution():
    # Magellan 315 (gpsd log): GLL time with 3 decimals, GGA and RMC with 2, one cycle
    text = (mk("GPGLL,3908.8200,N,00023.0832,W,120827.523,A")
            + mk("GPGGA,120827.52,3908.8200,N,00023.0832,W,1,06,2.1,00176,M,,,,")
            + mk("GPRMC,120827.52,A,3908.8200,N,00023.0832,W,00.0,000.0,130305,01.,W")
            + mk("GPGLL,3908.8201,N,00023.0832,W,120828.523,A"))
    fixes, _ = decode_bytes(text.encode())
    assert [f.sentences for f in fixes] == ["GLL+GGA+RMC", "GLL"]
    assert fixes[0].tod_s == pytest.approx(43707.523) and fixes[0].speed_mps == 0.0
    # 10 Hz with one decimal: consecutive cycles stay apart
    text = "".join(mk("GPGGA,1200%s,3908.8200,N,00023.0832,W,1,06,2.1,176,M,,,," % t)
                   for t in ("00.0", "00.1", "00.2"))
    fixes, _ = decode_bytes(text.encode())
    assert [f.tod_s for f in fixes] == pytest.approx([43200.0, 43200.1, 43200.2])


def test_strict_mode_keeps_the_good_messages_of_the_failing_chunk():
    """A strict error mid-chunk carries the messages decoded before it; iter_fixes yields
    every fix completed before the bad line and only then raises (nothing good is lost)."""
    from hybridnav.sensors.nmea import NmeaError, NmeaReader, format_sentence, iter_fixes

    good1 = format_sentence("GP", "GGA", ["120000.00", "4330.0000000", "N", "01020.0000000", "E",
                                           "1", "08", "0.9", "10.0", "M", "47.0", "M", "", ""])
    good2 = format_sentence("GP", "GGA", ["120001.00", "4330.0010000", "N", "01020.0000000", "E",
                                           "1", "08", "0.9", "10.0", "M", "47.0", "M", "", ""])
    bad = good2[:-5] + "00\r\n"  # same sentence, wrong checksum
    data = (good1 + good2 + bad + good1).encode()
    reader = NmeaReader(strict=True)
    with pytest.raises(NmeaError) as info:
        reader.feed(data)
    assert info.value.line_no == 3
    assert [m.tod_s for m in info.value.decoded] == [43200.0, 43201.0]
    assert [m.tod_s for m in reader.feed(b"")] == [43200.0]  # reading resumes after the bad line
    assert reader.finish() == []

    fixes = []
    with pytest.raises(NmeaError):
        for fix in iter_fixes([data], strict=True):
            fixes.append(fix)
    assert [f.tod_s for f in fixes] == [43200.0]  # 43201 was still an open cycle at the bad line
