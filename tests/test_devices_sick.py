"""SICK LMS2xx protocol layer and emulator: every test vector of PROTOCOLS.md Part 1 (§1.4, §1.14,
Appendix A), framing/resync properties, and the emulator's exact answers (no transport)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mcsmatch.devices import sick
from mcsmatch.devices.sick import SickLMSEmulator
from mcsmatch.errors import ProtocolError

H = bytes.fromhex

APPENDIX_A = H("""
02 80 D6 02 B0 69 41 CB 08 CB 08 C2 08 C2 08 C3 08 BA 08 B9 08 B0 08 9E 08 89 08 62 08 44 08 21
08 13 08 F8 07 E9 07 E9 07 E2 07 E7 07 E8 07 E5 07 F0 07 E8 07 E8 07 EA 07 E3 07 E3 07 E5 07 D0
07 C2 07 B8 07 C3 07 44 07 32 07 20 07 1F 07 17 07 01 07 2B 07 55 07 5F 07 57 07 43 07 58 07 15
08 B8 08 C2 08 AB 08 44 08 ED 07 A7 07 5E 07 1C 07 D4 06 86 06 82 06 CB 06 11 09 1B 09 24 09 2D
09 36 09 36 09 3F 09 3F 09 D5 08 34 08 F3 07 07 08 05 08 15 08 1D 08 1A 08 2B 08 15 08 16 08 15
08 09 08 FB 07 D8 07 02 08 EC 07 C7 07 7F 07 90 07 A1 12 75 12 37 10 20 0F E9 0E A5 0E 65 0E 30
0E FC 0D CB 0D 9B 0D 72 0D 3E 0D 11 0D E0 0C B3 0C 93 0C 67 0C 42 0C 25 0C 3D 0C 3E 0C 06 0C EC
0B D9 0B F6 0B F2 0B 0A 0C 17 0C 32 0C 43 0C 5E 0C 79 0C 6D 0C 51 0C 3C 0C 30 0C 31 0C 3F 0C 75
0C CC 0C 0F 0D 1C 0D 89 0D D6 0D 0A 0C C6 0B C9 0D D3 0D CF 0D BE 0D A3 0D 93 0D 87 0D 10 0D 6E
0D 92 0D A5 0D AC 0D AC 0D A9 0D 73 0D 6C 0D 60 0D 63 0D 5C 0D 4D 0D 45 0D 36 0D 1C 0D 13 0D D6
0C D5 0C 18 0D 1C 0D 16 0D 1C 0D F1 0C E9 0C E2 0C DC 0C E5 0C D2 0C CD 0C E6 0C D2 0C D8 0C D0
0C DB 0C D7 0C E1 0C D5 0C D7 0C DC 0C DB 0C D9 0C E4 0C E4 0C E6 0C E2 0C E8 0C E8 0C EC 0C FB
0C ED 0C F1 0C F6 0C FD 0C 03 0D 07 0D 0A 0D 1D 0D 1E 0D 27 0D 36 0D 44 0D 3C 0D 37 0D 41 0D 4A
0D 54 0D 62 0D 5B 0D 62 0D 77 0D 76 0A 71 0A 83 0A 82 0A 81 0A 80 0A 81 0A 82 0A 72 0A 92 0A 98
0D B1 0C BC 0C 26 0C 89 0B 20 0B 3D 0B A8 0B AF 0B B4 0B C0 0B C6 0B D0 0B DA 0B E2 0B E8 0B ED
0B F8 0B 0A 0C 03 0C 0F 0C 35 0C 41 0C 39 0C 28 0C F2 0B B7 0B 5A 0E CF 0D 92 0B B9 08 45 08 43
08 AB 08 26 0B 4F 0B 83 0B 30 0C 7F 0D 37 11 68 0F 70 0B 41 0B 7A 22 65 22 63 22 58 22 49 22 43
22 3E 22 33 22 2C 22 25 22 1D 22 15 22 15 22 18 22 07 22 05 22 00 22 FF 21 FD 21 F8 21 F1 21 E3
21 E0 21 D9 21 D2 21 D7 21 CB 21 D0 21 DA 21 CF 21 CF 21 D0 21 CB 21 CA 21 C2 21 C2 21 B9 21 B9
21 B4 21 B0 21 AF 21 9E 21 97 21 98 21 A4 21 A1 21 9C 21 C2 21 C3 21 BF 21 BF 21 C1 21 B4 21 B8
21 BF 21 C3 21 BD 21 C8 21 CA 21 C0 21 D0 21 D1 21 C5 21 CA 21 D1 21 F0 21 32 22 2F 22 2B 22 2F
22 2A 22 2F 22 2F 22 4F 22 5D 22 5E 22 70 22 86 22 B5 22 CC 22 1C 23 3C 05 48 05 D4 21 2F 23 FE
22 C0 22 2B 23 3C 05 3A 05 33 05 33 05 28 05 1E 05 1B 23 B1 22 D7 22 18 05 10 64 47
""")

MODE_OK = H("02 80 03 00 A0 00 10 16 0A")

# (purpose, telegram) from §1.4's table: framing + CRC must reproduce them byte for byte
REQUEST_VECTORS = [
    (sick.cmd_request_scan(), "02 00 02 00 30 01 31 18"),
    (sick.cmd_status(), "02 00 01 00 31 15 12"),
    (sick.cmd_mode(0x24), "02 00 02 00 20 24 34 08"),
    (sick.cmd_mode(0x25), "02 00 02 00 20 25 35 08"),
    (sick.cmd_install_mode(), "02 00 0A 00 20 00 53 49 43 4B 5F 4C 4D 53 BE C5"),
    (sick.cmd_set_baud(38400), "02 00 02 00 20 40 50 08"),
    (sick.cmd_set_baud(9600), "02 00 02 00 20 42 52 08"),
    (sick.cmd_set_baud(19200), "02 00 02 00 20 41 51 08"),
    (sick.cmd_set_baud(500000), "02 00 02 00 20 48 58 08"),
    (sick.cmd_variant(180, 50), "02 00 05 00 3B B4 00 32 00 3B 1F"),
    (sick.cmd_variant(180, 100), "02 00 05 00 3B B4 00 64 00 97 49"),
    (sick.cmd_variant(100, 100), "02 00 05 00 3B 64 00 64 00 1D 0F"),
    (sick.cmd_variant(100, 50), "02 00 05 00 3B 64 00 32 00 B1 59"),
    (sick.cmd_variant(100, 25), "02 00 05 00 3B 64 00 19 00 E7 72"),
    (sick.cmd_variant(180, 25), "02 00 05 00 3B B4 00 19 00 6D 34"),
    (sick.cmd_type(), "02 00 01 00 3A 1E 12"),
    (sick.cmd_reset(), "02 00 01 00 10 34 12"),
]

REPLY_VECTORS = [
    ("02 80 03 00 A0 00 10 16 0A", 0xA0, 0, "A0 00 10"),
    ("02 81 03 00 A0 00 10 36 1A", 0xA0, 1, "A0 00 10"),
    ("02 80 03 00 A0 01 10 14 0B", 0xA0, 0, "A0 01 10"),
    ("02 80 07 00 BB 01 B4 00 64 00 10 5B 30", 0xBB, 0, "BB 01 B4 00 64 00 10"),
    ("02 80 07 00 BB 01 B4 00 32 00 10 03 9D", 0xBB, 0, "BB 01 B4 00 32 00 10"),
    ("02 80 07 00 BB 01 64 00 64 00 10 4F BD", 0xBB, 0, "BB 01 64 00 64 00 10"),
    ("02 80 07 00 BB 01 64 00 32 00 10 17 10", 0xBB, 0, "BB 01 64 00 32 00 10"),
    ("02 80 07 00 BB 01 64 00 19 00 10 BB 46", 0xBB, 0, "BB 01 64 00 19 00 10"),
    ("02 80 07 00 BB 00 B4 00 32 00 10 23 8D", 0xBB, 0, "BB 00 B4 00 32 00 10"),
    ("02 80 0E 00 BA 4C 4D 53 32 30 30 3B 33 30 31 30 36 10 DD 97", 0xBA, 0,
     "BA 4C 4D 53 32 30 30 3B 33 30 31 30 36 10"),
    ("02 80 02 00 91 10 79 30", 0x91, 0, "91 10"),
    ("02 81 17 00 90 4C 4D 53 32 30 30 3B 33 30 31 30 36 33 3B 56 30 32 2E 30 36 20 13 64 5A",
     0x90, 1, "90 4C 4D 53 32 30 30 3B 33 30 31 30 36 33 3B 56 30 32 2E 30 36 20 13"),
]


# ------------------------------------------------------------------------------------ CRC
@pytest.mark.parametrize(
    ("data", "register", "wire"),
    [(b"123456789", 0xA656, "56 A6"), (b"Lammert Bies", 0x0811, "11 08"),
     (b" ", 0x0020, "20 00"), (b"", 0x0000, "00 00")],
)
def test_crc_check_values(data, register, wire):
    crc = sick.crc16(data)
    assert crc == register
    assert bytes((crc & 0xFF, crc >> 8)) == H(wire)


@pytest.mark.parametrize(("built", "expected"), REQUEST_VECTORS)
def test_request_telegrams_match_manual(built, expected):
    assert built == H(expected)


@pytest.mark.parametrize(("hexstr", "code", "address", "payload"), REPLY_VECTORS)
def test_reply_vectors_frame_and_crc(hexstr, code, address, payload):
    frame = H(hexstr)
    (t,) = sick.TelegramFramer().feed(frame)
    assert (t.command, t.address, t.reply) == (code, address, True)
    assert bytes((t.command,)) + t.data == H(payload)
    # and building it from its payload reproduces every byte, CRC included
    assert sick.build_telegram(H(payload), address=address, reply=True) == frame


def test_crc_of_appendix_a_and_power_on_status():
    assert len(APPENDIX_A) == 732
    assert sick.crc16(APPENDIX_A[:-2]) == 0x4764
    (t,) = sick.TelegramFramer().feed(H(REPLY_VECTORS[-1][0]))
    assert t.body.decode() == "LMS200;301063;V02.06 "
    assert t.status == 0x13 and sick.decode_status(t.status).level == "error"


# -------------------------------------------------------------------------------- decoding
def test_appendix_a_real_scan_decodes():
    (t,) = sick.TelegramFramer().feed(b"\x06" + APPENDIX_A)[1:]
    m = sick.decode_measurement(t)
    assert m.n_values == 361 and m.unit_m == 0.001
    assert m.raw_values[0] == 2251 and m.raw_values[180] == 0x0CD9 and m.raw_values[360] == 1304
    assert m.ranges[0] == pytest.approx(2.251) and m.ranges[360] == pytest.approx(1.304)
    assert int(np.count_nonzero(m.raw_values & 0xE000)) == 89
    assert m.status.raw == 0x10 and m.status.ok
    assert m.angles[0] == pytest.approx(-math.pi / 2) and m.angles[-1] == pytest.approx(math.pi / 2)
    assert m.angles[180] == pytest.approx(0.0, abs=1e-12)
    # in a 16 m mode the same words are 14-bit distances: the flag words become long ranges
    m16 = sick.decode_measurement(t, measuring_mode=0x04)
    flagged = (m.raw_values & 0xE000) != 0
    assert np.all(m16.ranges[flagged] > m.ranges[flagged])


@pytest.mark.parametrize(("frame", "unit"), [
    ("02 80 0E 00 B0 05 00 64 00 C8 00 FF 1F FA 20 F7 1F 10 44 37", 0.01),
    ("02 80 0E 00 B0 05 40 64 00 C8 00 FF 1F FA 20 F7 1F 10 48 31", 0.001),
])
def test_s7_small_frames(frame, unit):
    (t,) = sick.TelegramFramer().feed(H(frame))
    m = sick.decode_measurement(t)
    assert m.unit_m == unit
    r = m.ranges
    assert r[0] == pytest.approx(100 * unit) and r[1] == pytest.approx(200 * unit)
    assert math.isnan(r[2])
    assert r[3] == pytest.approx(250 * unit) and m.flags[3] == 1  # field A
    assert r[4] == math.inf
    assert list(m.flags) == [0, 0, 0, 1, 0]


def test_special_codes_map_to_nan_and_inf():
    codes = [0x1FFF, 0x1FFE, 0x1FFD, 0x1FFB, 0x1FFA, 0x1FF9, 0x1FF7, 0x1FF6]
    payload = sick.encode_measurement([0.0] * len(codes))  # a template of the right length
    raw = bytearray(payload)
    for i, c in enumerate(codes):
        raw[3 + 2 * i: 5 + 2 * i] = c.to_bytes(2, "little")
    m = sick.decode_measurement(bytes(raw))
    assert np.isnan(m.ranges[:6]).all()
    assert m.ranges[6] == math.inf
    assert m.ranges[7] == pytest.approx(0x1FF6 * 0.01)


def test_decode_rejects_bad_lengths_and_units():
    good = sick.encode_measurement([1.0, 2.0, 3.0])
    with pytest.raises(ProtocolError, match="claims 3 values"):
        sick.decode_measurement(good[:-2] + good[-1:])
    with pytest.raises(ProtocolError, match="reserved unit"):
        sick.decode_measurement(good[:2] + bytes((good[2] | 0xC0,)) + good[3:])
    with pytest.raises(ProtocolError, match="0xB0"):
        sick.decode_measurement(b"\xa0\x00\x10")
    with pytest.raises(ProtocolError, match="not a distance mode"):
        sick.decode_measurement(good, measuring_mode=0x3F)
    # the two optional index bytes are only read when enabled
    with_idx = sick.encode_measurement([1.0, 2.0, 3.0], indices=(7, 9))
    m = sick.decode_measurement(with_idx, indices=True)
    assert (m.scan_index, m.telegram_index) == (7, 9)
    with pytest.raises(ProtocolError):
        sick.decode_measurement(with_idx)


@pytest.mark.parametrize(("n", "first", "last"), [
    (181, -90.0, 90.0), (361, -90.0, 90.0), (101, -50.0, 50.0), (201, -50.0, 50.0),
    (401, -50.0, 50.0)])
def test_variant_angles(n, first, last):
    a = np.rad2deg(sick.beam_angles(n))
    assert a.size == n and a[0] == pytest.approx(first) and a[-1] == pytest.approx(last)
    assert np.allclose(np.diff(a), (last - first) / (n - 1))


@settings(max_examples=60, deadline=None)
@given(st.lists(st.one_of(st.floats(0.0, 81.0), st.just(math.inf), st.just(math.nan)),
                min_size=1, max_size=401),
       st.sampled_from([0.01, 0.001]))
def test_encode_decode_round_trip(ranges, unit):
    r = np.array(ranges)
    m = sick.decode_measurement(sick.encode_measurement(r, unit_m=unit))
    over = ~np.isnan(r) & (np.isinf(r) | (np.rint(np.nan_to_num(r, posinf=0) / unit) >= 0x1FF7))
    assert np.array_equal(np.isnan(m.ranges), np.isnan(r))
    assert np.all(np.isinf(m.ranges[over]))
    ok = ~np.isnan(r) & ~over
    assert np.allclose(m.ranges[ok], r[ok], atol=unit / 2 + 1e-9)


def test_status_byte_bits():
    s = sick.decode_status(0x10)
    assert (s.code, s.device_class, s.restart, s.implausible, s.pollution) == (0, 2, False, False,
                                                                             False)
    s = sick.decode_status(0xE3)
    assert s.level == "error" and s.restart and s.implausible and s.pollution and not s.ok
    assert sick.decode_status(0x07).level == "reserved"
    with pytest.raises(ProtocolError):
        sick.decode_status(256)


def test_baud_codes():
    assert [sick.baud_code(b) for b in (9600, 19200, 38400, 500000)] == [0x8067, 0x8033, 0x8019,
                                                                       0x8001]
    assert sick.baud_from_code(0x8019) == 38400
    with pytest.raises(ProtocolError):
        sick.baud_code(115200)


def test_stream_rates_match_table():
    assert sick.max_scan_rate_hz(181, 500000) == 75.0
    assert sick.max_scan_rate_hz(361, 500000) == 37.5
    assert sick.line_rate_hz(361, 38400) == pytest.approx(5.2, abs=0.05)
    assert sick.line_rate_hz(181, 9600) == pytest.approx(2.6, abs=0.05)


# -------------------------------------------------------------------------------- framing
def test_garbage_resync_vector():
    f = sick.TelegramFramer()
    out = f.feed(H("02 80 FF FF 02 15 06 00 02") + MODE_OK)
    telegrams = [e for e in out if isinstance(e, sick.Telegram)]
    assert len(telegrams) == 1 and telegrams[0].raw == MODE_OK
    assert f.bad_lengths == 1 and f.resyncs == 1
    # the 15 and 06 bytes sit inside garbage: skipped, not taken for a NAK and an ACK
    assert [e for e in out if isinstance(e, sick.Handshake)] == []
    assert f.skipped_bytes == 9
    # in sync (at the start, or right after a valid frame) they are handshake bytes
    assert sick.TelegramFramer().feed(b"\x15" + MODE_OK + b"\x06") == [
        sick.Handshake(False), sick.TelegramFramer().feed(MODE_OK)[0], sick.Handshake(True)]


def test_crc_error_drops_frame_and_resyncs_on_next():
    bad = bytearray(APPENDIX_A)
    bad[-1] ^= 0xFF
    f = sick.TelegramFramer()
    out = f.feed(bytes(bad) + MODE_OK)
    assert [t.command for t in out if isinstance(t, sick.Telegram)] == [0xA0]
    assert f.crc_errors == 1


def test_corrupted_long_length_does_not_swallow_next_frame():
    # a header corrupted to claim 800 bytes must not eat the good frame right behind it
    junk = H("02 80 1A 03") + b"\x00" * 4
    f = sick.TelegramFramer()
    first = f.feed(junk + MODE_OK)
    assert first == []  # the claimed 806-byte frame is not complete yet
    assert f.feed(APPENDIX_A) == []  # 749 bytes: still short of the claimed 800
    out = f.feed(APPENDIX_A)  # now the claim fails its CRC; both real frames behind it survive
    cmds = [t.command for t in out if isinstance(t, sick.Telegram)]
    assert cmds == [0xA0, 0xB0, 0xB0] and f.crc_errors == 1


def test_split_byte_by_byte_equals_whole():
    stream = b"\x06" + MODE_OK + APPENDIX_A + H("02 80 07 00 BB 01 B4 00 32 00 10 03 9D")
    whole = sick.TelegramFramer().feed(stream)
    f = sick.TelegramFramer()
    pieces = [e for i in range(len(stream)) for e in f.feed(stream[i:i + 1])]
    assert pieces == whole and len(whole) == 4 and f.pending == 0


def test_address_filter_and_host_direction():
    assert sick.TelegramFramer(address=1).feed(MODE_OK) == []
    (t,) = sick.TelegramFramer(replies=False).feed(sick.cmd_install_mode())
    assert t.command == 0x20 and not t.reply and t.body == b"\x00SICK_LMS"


def test_build_rejects_bad_input():
    with pytest.raises(ProtocolError):
        sick.build_telegram(b"")
    with pytest.raises(ProtocolError):
        sick.build_telegram(b"\x30", address=200)
    with pytest.raises(ProtocolError, match="8 ASCII"):
        sick.cmd_install_mode("short")
    with pytest.raises(ProtocolError):
        sick.cmd_set_baud(115200)


# ---------------------------------------------------------------- emulator, no transport
def _const_source(value: float = 2.0):
    return lambda k, angles: (np.full(angles.size, value), None)


def _exchange(emu: SickLMSEmulator, request: bytes, now: float = 0.0) -> bytes:
    emu.receive(request, now)
    out = b""
    while (unit := emu.next_output(now)) is not None:
        out += unit.data
        if unit.then_baud is not None:
            emu.set_baud(unit.then_baud)
    return out


@pytest.fixture
def emu():
    e = SickLMSEmulator(source=_const_source(), send_power_on=False)
    return e


@pytest.mark.parametrize(("request_hex", "response_hex"), [
    ("02 00 02 00 20 24 34 08", "06 02 80 03 00 A0 00 10 16 0A"),                 # S2 start
    ("02 00 0A 00 20 00 53 49 43 4B 5F 4C 4D 53 BE C5", "06 02 80 03 00 A0 00 10 16 0A"),  # S3
    ("02 00 05 00 3B B4 00 64 00 97 49", "06 02 80 07 00 BB 01 B4 00 64 00 10 5B 30"),    # S4
    ("02 00 05 00 3B B4 00 32 00 3B 1F", "06 02 80 07 00 BB 01 B4 00 32 00 10 03 9D"),
    ("02 00 05 00 3B 64 00 64 00 1D 0F", "06 02 80 07 00 BB 01 64 00 64 00 10 4F BD"),
    ("02 00 05 00 3B 64 00 32 00 B1 59", "06 02 80 07 00 BB 01 64 00 32 00 10 17 10"),
    ("02 00 05 00 3B 64 00 19 00 E7 72", "06 02 80 07 00 BB 01 64 00 19 00 10 BB 46"),
    ("02 00 05 00 3B B4 00 19 00 6D 34", "06 02 80 07 00 BB 00 B4 00 32 00 10 23 8D"),    # refused
    ("02 00 02 00 20 40 50 08", "06 02 80 03 00 A0 00 10 16 0A"),                 # S5
    ("02 00 01 00 3A 1E 12",
     "06 02 80 0E 00 BA 4C 4D 53 32 30 30 3B 33 30 31 30 36 10 DD 97"),           # S6 type
    ("02 00 01 00 10 34 12", "06 02 80 02 00 91 10 79 30"),                       # S6 reset
])
def test_emulator_answers_exactly_as_vectors(emu, request_hex, response_hex):
    out = _exchange(emu, H(request_hex))
    assert out[: len(H(response_hex))] == H(response_hex)
    rest = sick.TelegramFramer().feed(out[len(H(response_hex)):])
    if request_hex.endswith("20 24 34 08"):  # continuous output follows, without ACKs
        assert [t.command for t in rest] == [0xB0]
    elif request_hex.endswith("10 34 12"):  # reset: the power-on telegram follows
        assert [t.command for t in rest] == [0x90]
        assert rest[0].body == b"LMS200;301063;V02.06 "
    else:
        assert rest == []


def test_emulator_stop_vector_and_wrong_password(emu):
    _exchange(emu, sick.cmd_mode(0x24))
    assert emu.streaming
    emu._out.clear()
    assert _exchange(emu, H("02 00 02 00 20 25 35 08"))[:10] == H("06 02 80 03 00 A0 00 10 16 0A")
    assert not emu.streaming
    wrong = _exchange(emu, sick.cmd_install_mode("SICK_BAD"))
    assert wrong == H("06 02 80 03 00 A0 01 10 14 0B")  # S3 wrong password


def test_emulator_baud_switch_after_reply(emu):
    assert emu.baud == 9600
    emu.receive(sick.cmd_set_baud(38400), 0.0)
    ack = emu.next_output(0.0)
    reply = emu.next_output(0.0)
    assert ack.data == b"\x06" and emu.baud == 9600  # reply still at the old rate
    assert reply.then_baud == 38400


def test_emulator_nak_refusals_and_status_block(emu):
    bad = bytearray(sick.cmd_status())
    bad[-1] ^= 1
    assert _exchange(emu, bytes(bad)) == b"\x15"
    (t,) = sick.TelegramFramer().feed(_exchange(emu, sick.request(b"\x99"))[1:])
    assert t.command == 0x92
    # config write needs installation mode
    (t,) = sick.TelegramFramer().feed(_exchange(emu, sick.cmd_write_config(bytes(34)))[1:])
    assert t.command == 0x92
    (t,) = sick.TelegramFramer().feed(_exchange(emu, sick.cmd_status())[1:])
    assert t.command == 0xB1 and len(t.data) == 153 and t.raw[2:4] == H("9A 00")
    st_ = sick.parse_device_status(t)
    assert (st_.operating_mode, st_.scan_angle, st_.resolution_cdeg, st_.baud, st_.unit) == (
        0x25, 180, 50, 9600, 0)


def test_emulator_config_write_changes_units(emu):
    (t,) = sick.TelegramFramer().feed(_exchange(emu, sick.cmd_read_config())[1:])
    cfg = sick.parse_config(t)
    assert cfg.unit == 0 and len(cfg.raw) == 34
    _exchange(emu, sick.cmd_install_mode())
    reply = _exchange(emu, sick.cmd_write_config(cfg.replace(unit=1)))
    (t,) = sick.TelegramFramer().feed(reply[1:])
    assert sick.parse_config(t).unit == 1
    out = _exchange(emu, sick.cmd_request_scan())
    (t,) = sick.TelegramFramer().feed(out[1:])
    m = sick.decode_measurement(t)
    assert m.unit_m == 0.001 and np.allclose(m.ranges, 2.0)


def test_emulator_streams_newest_scan_at_mirror_rate(emu):
    _exchange(emu, sick.cmd_mode(0x24), now=0.0)
    seqs = []
    for now in np.arange(0.0, 1.0, 0.05):  # polled every 50 ms: scans are dropped, not queued
        unit = emu.next_output(float(now))
        if unit is not None:
            seqs.append(unit.scan.seq)
    assert seqs == sorted(set(seqs))
    assert all(b - a >= 1 for a, b in zip(seqs, seqs[1:]))
    assert seqs[-1] == int(0.95 * 37.5)  # the newest complete 0.5-degree scan
