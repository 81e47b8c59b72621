"""Hokuyo SCIP 2.0 protocol layer and emulator: every test vector H1-H14 of PROTOCOLS.md §2.14,
the §2.3 check characters, §2.4 encodings, §2.8 error codes, §2.10 timestamp wrap, and the
emulator's exact answers (no transport)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mcsmatch.devices import hokuyo as scip
from mcsmatch.devices.hokuyo import HokuyoURG, HokuyoURGEmulator
from mcsmatch.devices.hokuyo.emulator import _ERROR_CODES
from mcsmatch.errors import DeviceTimeout, ProtocolError

H1 = (b"VV\n", b"VV\n00P\nVEND:Hokuyo Automatic Co.,Ltd.;[\nPROD:SOKUIKI Sensor URG-04LX-UG01"
      b"(Simple-URG);[\nFIRM:3.4.03(17/Dec./2012);T\nPROT:SCIP 2.0;N\nSERI:H1510998;V\n\n")
H2 = (b"PP\n", b"PP\n00P\nMODL:URG-04LX(Hokuyo Automatic Co.,Ltd.);N\nDMIN:20;4\nDMAX:5600;_\n"
      b"ARES:1024;\\\nAMIN:44;7\nAMAX:725;o\nAFRT:384;6\nSCAN:600;e\n\n")
H3 = (b"II\n", b"II\n00P\nMODL:URG-04LX(Hokuyo Automatic Co.,Ltd.);N\nLASR:OFF;7\n"
      b"SCSP:Initial(600[rpm])<-Default setting by user;A\nMESM:IDLE;:\n"
      b"SBPS:19200[bps]<-Default setting by user;A\nTIME:081615;N\nSTAT:Sensor works well.;8\n\n")
H6 = (b"GD0384039001\n", b"GD0384039001\n00P\nm2@0?\n0?X0?Y1Dh00000C0oo00DA\n\n")
H7 = (b"GD0044008500\n",
      b"GD0044008500\n00P\n01>8G\n00D01h03L05006T08809\\0;@0<d0>H0?l0AP0C40DX0F<0G`0ID0Jh0LL0N00OT"
      b"0a\nQ80R\\0T@0Ud0WH0Xl0ZP0\\40]X0_<0``0bD0ch0eL0g00hT0j80k\\0m@0nd10H7\n\n")
H8 = (b"GD0044080001\n", b"GD0044080001\n04T\n\n")
H9 = (b"MD0384038601002\n",
      b"MD0384038601002\n00P\n\nMD0384038601001\n99b\n00?Xg\n0GL0GM0GN<\n\n"
      b"MD0384038601000\n99b\n00A<M\n0GL0GK0GN:\n\n")
H10 = (b"MS0384038600001\n", b"MS0384038600001\n00P\n\nMS0384038600000\n99b\n0?oo=\nCBoo003\n\n")


def _reply_bytes(req: scip.ScanRequest, status: bytes, ts: int, values, remaining=None) -> bytes:
    return (req.line(remaining) + b"\n" + scip.encode_line(status)
            + scip.encode_line(scip.encode_value(ts, 4))
            + scip.split_data(scip.encode_values(values, req.width)) + b"\n")


# ---------------------------------------------------------------------- sums and encodings
@pytest.mark.parametrize(("text", "char"), [
    (b"00", "P"), (b"99", "b"), (b"02", "R"), (b"03", "S"), (b"04", "T"), (b"0E", "e"),
    (b"10", "Q"), (b"m2@0", "?"), (b"PROT:SCIP 2.0", "N"), (b"DMIN:20", "4"),
    (b"SERI:H1510998", "V")])
def test_check_characters(text, char):
    assert chr(scip.check_char(text)) == char


@pytest.mark.parametrize(("value", "width", "chars"), [
    (1234, 2, b"CB"), (5432, 3, b"1Dh"), (16_000_000, 4, b"m2@0")])
def test_spec_encodings(value, width, chars):
    assert scip.encode_value(value, width) == chars
    assert scip.decode_value(chars) == value
    assert scip.encode_values([value], width) == chars
    assert scip.decode_values(chars, width).tolist() == [value]


@settings(max_examples=80, deadline=None)
@given(st.sampled_from([2, 3, 4]).flatmap(
    lambda w: st.tuples(st.just(w), st.lists(st.integers(0, (1 << (6 * w)) - 1), max_size=300))))
def test_encoding_round_trip_and_line_splitting(case):
    width, values = case
    enc = scip.encode_values(values, width)
    assert scip.decode_values(enc, width).tolist() == values
    lines = scip.split_data(enc).split(b"\n")[:-1]
    assert all(len(ln) == 65 for ln in lines[:-1])
    assert all(scip.check_char(ln[:-1]) == ln[-1] for ln in lines)
    assert b"".join(ln[:-1] for ln in lines) == enc


def test_encoding_errors():
    with pytest.raises(ProtocolError):
        scip.encode_value(4096, 2)
    with pytest.raises(ProtocolError):
        scip.decode_value(b"0p")
    with pytest.raises(ProtocolError):
        scip.decode_values(b"0000", 3)
    with pytest.raises(ProtocolError):
        scip.command("BM", tag="bad;tag")


# ------------------------------------------------------------------------- vector replies
def _parse_all(data: bytes) -> list[scip.ScipReply]:
    p = scip.ReplyParser()
    replies = p.feed(data)
    assert p.pending == 0
    return replies


def test_h1_vv_real_capture():
    (r,) = _parse_all(H1[1])
    assert r.valid and r.echo == b"VV" and r.status == b"00"
    info = scip.parse_info(r)
    assert info["PROT"] == "SCIP 2.0" and info["SERI"] == "H1510998"
    assert info["FIRM"] == "3.4.03(17/Dec./2012)" and info["VEND"] == "Hokuyo Automatic Co.,Ltd."


def test_h1_misspelled_vendor_fails_its_sum():
    bad = H1[1].replace(b"Co.,Ltd.;[", b"Co., Ltd.;[")
    (r,) = scip.ReplyParser().feed(bad)
    assert r.bad_lines == 1 and not r.valid


def test_h2_pp_geometry():
    (r,) = _parse_all(H2[1])
    p = scip.HokuyoParams.from_info(scip.parse_info(r))
    assert (p.dmin_mm, p.dmax_mm, p.ares, p.amin, p.amax, p.afrt, p.scan_rpm) == (
        20, 5600, 1024, 44, 725, 384, 600)
    assert p.scan_period == pytest.approx(0.1)
    assert math.degrees(p.step_angle(44)) == pytest.approx(-119.53125)
    assert math.degrees(p.step_angle(725)) == pytest.approx(119.8828125)
    assert p.step_angle(44) == pytest.approx(-2.08621, abs=1e-5)
    assert p.step_angle(725) == pytest.approx(2.09235, abs=1e-5)
    with pytest.raises(ProtocolError, match="SCAN"):
        scip.HokuyoParams.from_info({k: v for k, v in scip.parse_info(r).items() if k != "SCAN"})


def test_h3_ii():
    (r,) = _parse_all(H3[1])
    info = scip.parse_info(r)
    assert r.valid and info["LASR"] == "OFF" and info["STAT"] == "Sensor works well."


@pytest.mark.parametrize(("data", "status"), [
    (b"BM\n00P\n\n", b"00"), (b"BM\n02R\n\n", b"02"), (b"QT\n00P\n\n", b"00"),
    (b"SS115200\n00P\n\n", b"00"), (b"SS019200\n03S\n\n", b"03"), (b"TM0\n00P\n\n", b"00"),
    (b"TM2\n00P\n\n", b"00"), (b"BM;abc_1\n00P\n\n", b"00"), (H8[1], b"04")])
def test_h4_h5_h8_h11_h12_h13_status_replies(data, status):
    (r,) = _parse_all(data)
    assert r.valid and r.status == status and r.lines == ()


def test_h12_tm1_time():
    (r,) = _parse_all(b"TM1\n00P\nBT9LK\n\n")
    assert scip.decode_value(r.lines[0]) == 4866652


def test_h6_gd_seven_steps():
    (r,) = _parse_all(H6[1])
    d = scip.decode_scan_reply(r)
    assert d.timestamp_ms == 16_000_000
    assert d.values.tolist() == [1000, 1001, 5432, 0, 19, 4095, 20]
    rng = scip.ranges_from_mm(d.values)
    assert rng[0] == 1.0 and rng[1] == 1.001 and rng[5] == 4.095 and rng[6] == 0.02
    assert rng[2] == 5.432
    assert rng[3] == math.inf and math.isnan(rng[4])
    # the encoder rebuilds the reply byte for byte
    req = scip.parse_scan_request(b"GD0384039001")
    assert _reply_bytes(req, b"00", 16_000_000, d.values) == H6[1]


def test_h7_value_split_across_lines():
    (r,) = _parse_all(H7[1])
    assert [len(x) for x in r.lines] == [4, 64, 62]
    d = scip.decode_scan_reply(r)
    assert d.timestamp_ms == 5000 and d.values.tolist() == list(range(20, 4121, 100))
    assert _reply_bytes(d.request, b"00", 5000, d.values) == H7[1]


def test_h9_md_stream():
    replies = _parse_all(H9[1])
    assert [r.status for r in replies] == [b"00", b"99", b"99"]
    scans = [scip.decode_scan_reply(r) for r in replies[1:]]
    assert [s.request.remaining for s in scans] == [1, 0]
    assert [s.timestamp_ms for s in scans] == [1000, 1100]
    assert [s.values.tolist() for s in scans] == [[1500, 1501, 1502], [1500, 1499, 1502]]
    req = scip.parse_scan_request(b"MD0384038601002")
    assert _reply_bytes(req, b"99", 1000, [1500, 1501, 1502], remaining=1) == \
        b"MD0384038601001\n99b\n00?Xg\n0GL0GM0GN<\n\n"


def test_h10_ms_two_char():
    replies = _parse_all(H10[1])
    d = scip.decode_scan_reply(replies[1])
    assert d.request.width == 2 and d.timestamp_ms == 65535
    assert d.values.tolist() == [1234, 4095, 0]


def test_h14_full_scan_is_2134_bytes():
    req = scip.parse_scan_request(b"GD0044072500")
    data = _reply_bytes(req, b"00", 123456, np.full(682, 1000))
    assert len(data) == 2134 and data.count(b"\n") == 36
    (r,) = _parse_all(data)
    assert scip.decode_scan_reply(r).values.size == 682


def test_error_codes_and_dmax():
    v = np.array([0, 1, 2, 6, 7, 8, 9, 10, 17, 18, 19, 20, 5600, 5601])
    r = scip.ranges_from_mm(v)
    assert r[0] == math.inf
    assert np.isnan(r[1:11]).all()
    assert r[11] == 0.02 and r[12] == 5.6 and r[13] == math.inf
    utm = scip.HokuyoParams(dmax_mm=30000)
    r2 = scip.ranges_from_mm(np.array([0, 1, 2, 5]), utm)
    assert r2[1] == math.inf and np.isnan(r2[[0, 2, 3]]).all()


def test_decode_rejects_corruption():
    good = H7[1]
    # a flipped bit in a data character
    i = good.index(b"0;@")
    bad = bytearray(good)
    bad[i] ^= 0x04
    (r,) = scip.ReplyParser().feed(bytes(bad))
    assert not r.valid
    with pytest.raises(ProtocolError, match="check"):
        scip.decode_scan_reply(r)
    # dropping '@' (0x40) keeps the check character (sum mod 64) but the length gives it away
    dropped = good.replace(b"0;@0<", b"0;0<", 1)
    (r,) = scip.ReplyParser().feed(dropped)
    assert r.bad_lines == 0
    with pytest.raises(ProtocolError, match="64 characters"):
        scip.decode_scan_reply(r)
    with pytest.raises(ProtocolError, match="status 04"):
        scip.decode_scan_reply(_parse_all(H8[1])[0])


def test_parser_split_bytes_and_resync_at_expected_echo():
    stream = H9[1] * 2
    whole = scip.ReplyParser().feed(stream)
    p = scip.ReplyParser()
    pieces = [r for i in range(len(stream)) for r in p.feed(stream[i:i + 1])]
    assert pieces == whole and len(whole) == 6
    # the terminator of the first scan reply is corrupted: the two replies merge
    merged = H9[1].replace(b"0GN<\n\nMD", b"0GN<\nXMD", 1)
    p = scip.ReplyParser(resync_prefixes=(b"MD0384038601",))
    out = p.feed(merged)
    scans = [scip.decode_scan_reply(r) for r in out if r.valid and r.status == b"99"]
    assert [s.timestamp_ms for s in scans] == [1000, 1100]
    assert p.resyncs == 1


def test_timestamp_unwrap():
    u = scip.TimestampUnwrapper()
    seq = [scip.TIMESTAMP_MODULUS - 200, scip.TIMESTAMP_MODULUS - 100, 0, 100]
    t = [u(x) for x in seq]
    assert np.allclose(np.diff(t), 0.1) and u.wraps == 1
    with pytest.raises(ProtocolError):
        u(scip.TIMESTAMP_MODULUS)


# ---------------------------------------------------------------- emulator, no transport
def _source(mm):
    def src(k, angles):
        r = np.full(angles.size, 1.5)
        for step, v in mm.items():
            r[step] = v
        return r, None
    return src


def _exchange(emu: HokuyoURGEmulator, request: bytes, now: float = 0.0) -> bytes:
    emu.receive(request, now)
    out = b""
    while (unit := emu.next_output(now)) is not None:
        out += unit.data
    return out


@pytest.fixture
def urg():
    return HokuyoURGEmulator(source=_source({}), timer_start_ms=0x081615)


@pytest.mark.parametrize("vector", [H1, H2, H3, H8])
def test_emulator_info_replies_exactly(urg, vector):
    assert _exchange(urg, vector[0]) == vector[1]


def test_emulator_status_codes(urg):
    assert _exchange(urg, b"BM\n") == b"BM\n00P\n\n"
    assert _exchange(urg, b"BM\n") == b"BM\n02R\n\n"  # H4: already on
    assert _exchange(urg, b"QT\n") == b"QT\n00P\n\n"  # H5
    assert _exchange(urg, b"BM;abc_1\n") == b"BM;abc_1\n00P\n\n"  # H13
    urg.receive(b"SS115200\n", 0.0)
    unit = urg.next_output(0.0)
    assert unit.data == b"SS115200\n00P\n\n" and unit.then_baud == 115200  # H11, after reply
    assert _exchange(urg, b"SS019200\n") == b"SS019200\n03S\n\n"
    assert _exchange(urg, b"TM0\n") == b"TM0\n00P\n\n"  # H12
    assert _exchange(urg, b"BM\n").startswith(b"BM\n0E")  # refused in time mode
    tm1 = _exchange(urg, b"TM1\n", now=1.0)
    assert tm1.startswith(b"TM1\n00P\n")
    assert scip.decode_value(tm1.split(b"\n")[2][:4]) == 0x081615 + 1000
    assert _exchange(urg, b"TM2\n") == b"TM2\n00P\n\n"
    assert _exchange(urg, b"TM2\n") == b"TM2\n03S\n\n"
    assert _exchange(urg, b"XX\n") == b"XX\n0Ee\n\n"
    assert _exchange(urg, b"GD0044072500\n").startswith(b"GD0044072500\n10")  # laser off
    assert _exchange(urg, b"GD0400030001\n")[13:15] == b"05"
    assert _exchange(urg, b"MD0044072501x00\n")[16:18] == b"06"
    assert _exchange(urg, b"BM;" + b"a" * 17 + b"\n")[21:23] == b"0G"


def test_emulator_gd_cluster_minimum_and_codes():
    urg = HokuyoURGEmulator(source=_source({384: 1.0, 385: 0.8, 386: math.inf, 387: 6.0,
                                            388: math.nan}))
    _exchange(urg, b"BM\n")
    (r,) = _parse_all(_exchange(urg, b"GD0384038802\n", now=0.25))
    d = scip.decode_scan_reply(r)
    assert d.values[0] == 800  # minimum of the cluster
    assert d.values[1] == 0  # inf and beyond DMAX: "no echo" code 0
    assert d.values[2] in _ERROR_CODES  # NaN: one of the SCIP error codes (below 20 mm)
    assert d.timestamp_ms == 100  # step 0 of the last complete revolution (0.1-0.2 s)


def test_emulator_md_counts_down_and_stops(urg):
    out = _exchange(urg, b"MD0384038601002\n")
    assert out == b"MD0384038601002\n00P\n\n"
    seen = []
    for now in np.arange(0.0, 1.0, 0.01):
        u = urg.next_output(float(now))
        if u is not None:
            (r,) = _parse_all(u.data)
            seen.append(scip.decode_scan_reply(r))
    assert [s.request.remaining for s in seen] == [1, 0]
    assert np.diff([s.timestamp_ms for s in seen]).tolist() == [100]
    assert not urg.laser_on


def test_emulator_scip11_boot():
    urg = HokuyoURGEmulator(source=_source({}), scip1=True)
    assert _exchange(urg, b"QT\n") == b"QT\nE\n\n"
    assert _exchange(urg, b"SCIP2.0\n") == b"SCIP2.0\n0\n\n"
    assert _exchange(urg, b"QT\n") == b"QT\n00P\n\n"


# ------------------------------------------------------------ reader on an injected port
class FakePort:
    """A minimal pyserial-like port: replies are scripted per command line written."""

    name = "fake0"
    baudrate = 19200
    timeout = 0.01

    def __init__(self, script):
        self.script = script  # command line -> bytes to return
        self.rx = bytearray()
        self.written: list[bytes] = []

    @property
    def in_waiting(self) -> int:
        return len(self.rx)

    def read(self, n: int) -> bytes:
        out = bytes(self.rx[:n])
        del self.rx[:n]
        return out

    def write(self, data: bytes) -> int:
        for line in data.split(b"\n")[:-1]:
            self.written.append(line)
            self.rx += self.script.get(line, b"")
        return len(data)

    def flush(self) -> None:
        pass

    def reset_input_buffer(self) -> None:
        self.rx.clear()

    def close(self) -> None:
        pass


def _scan_reply(remaining: int, ts: int) -> bytes:
    req = scip.parse_scan_request(b"MD0384038601000")
    return (req.line(remaining) + b"\n" + scip.encode_line(b"99")
            + scip.encode_line(scip.encode_value(ts, 4))
            + scip.split_data(scip.encode_values([1500, 1501, 1502], 3)) + b"\n")


def test_reader_skips_error_statuses_and_duplicates_on_an_injected_port():
    stream = (b"MD0384038601000\n00P\n\n" + _scan_reply(0, 1000)
              + b"MD0384038601000\n" + scip.encode_line(b"50") + b"\n"  # hardware trouble
              + _scan_reply(0, 1000)  # a repeated scan (same timestamp)
              + _scan_reply(0, 1100))
    port = FakePort({b"MD0384038601000": stream, b"QT": b"QT\n00P\n\n"})
    urg = HokuyoURG(port, timeout=0.5)
    urg.start_stream(384, 386)
    scans = [urg.read_scan(), urg.read_scan()]
    assert [s.device_timestamp for s in scans] == [1.0, 1.1]
    assert np.allclose(scans[0].ranges, [1.5, 1.501, 1.502])
    assert urg.stats.error_statuses == 1 and urg.stats.duplicates == 1
    with pytest.raises(DeviceTimeout, match="fake0.*MD0384038601"):
        urg.read_scan(timeout=0.1)
    urg.stop_stream()
    assert port.written[-1] == b"QT"
    urg.close()
