from __future__ import annotations

import math

from hypothesis import given, settings
from hypothesis import strategies as st

from services.devices.create import protocol as oi
from services.devices.create.emulator import RESET_BANNER
from services.devices.create.profiles import CREATE2
from services.devices.create.stream import StreamParser, StreamParserConfig, parse_all

GOLDEN_1 = bytes([19, 5, 29, 2, 25, 13, 0, 163])
GOLDEN_2 = bytes([19, 8, 7, 3, 43, 4, 210, 44, 255, 251, 180])
IDS_2 = (7, 43, 44)


def frame(ids: tuple[int, ...], seed: int) -> bytes:
    """A valid frame with deterministic values."""
    values = []
    for k, pid in enumerate(ids):
        spec = oi.PACKETS[pid]
        span = 1 << (8 * spec.size)
        raw = (seed * 7919 + k * 104729) % span
        if spec.signed and raw >= span // 2:
            raw -= span
        values.append((pid, raw))
    return oi.encode_stream_frame(values)


def test_golden_frames_decode() -> None:
    (f1,) = parse_all(GOLDEN_1)
    assert dict(f1) == {29: 2 * 256 + 25, 13: False}
    (f2,) = parse_all(GOLDEN_2, IDS_2)
    assert f2[7] == oi.BumpsWheelDrops(True, True, False, False)
    assert f2[43] == 1234 and f2[44] == (-5) & 0xFFFF
    assert f2.raw == GOLDEN_2 and f2.start == 0 and f2.ids == IDS_2


def test_clean_stream() -> None:
    frames = [frame(CREATE2.stream_packets, s) for s in range(50)]
    parser = StreamParser(StreamParserConfig(CREATE2.stream_packets))
    out = parser.feed(b"".join(frames))
    assert [f.raw for f in out] == frames
    assert (parser.stats.good_frames, parser.stats.bad_frames, parser.stats.junk_bytes) == (50, 0, 0)


def test_shifted_stream_starts_mid_frame() -> None:
    frames = [frame(IDS_2, s) for s in range(5)]
    data = b"".join(frames)[4:]  # we opened the port in the middle of a frame
    for parser in (StreamParser(), StreamParser(StreamParserConfig(IDS_2))):
        out = parser.feed(data)
        assert [f.raw for f in out] == frames[1:]
        assert parser.stats.junk_bytes == len(frames[0]) - 4


def test_split_at_every_byte_boundary() -> None:
    data = GOLDEN_1 + GOLDEN_2 + GOLDEN_2
    for cut in range(len(data) + 1):
        for cut2 in range(cut, len(data) + 1):
            parser = StreamParser()
            out = parser.feed(data[:cut]) + parser.feed(data[cut:cut2]) + parser.feed(data[cut2:])
            assert [f.raw for f in out] == [GOLDEN_1, GOLDEN_2, GOLDEN_2], (cut, cut2)
    parser = StreamParser(StreamParserConfig(IDS_2))
    out = [f for b in (GOLDEN_2 * 3) for f in parser.feed(bytes([b]))]  # one byte at a time
    assert len(out) == 3 and parser.pending == 0


def test_corrupted_checksum_is_rejected_and_next_frame_found() -> None:
    bad = bytearray(GOLDEN_2)
    bad[-1] ^= 0x01
    parser = StreamParser(StreamParserConfig(IDS_2))
    out = parser.feed(bytes(bad) + GOLDEN_2)
    assert [f.raw for f in out] == [GOLDEN_2]
    assert parser.stats.bad_frames >= 1 and parser.stats.bad_checksums == 1
    bad_data = bytearray(GOLDEN_2)
    bad_data[4] ^= 0x10  # corrupted data byte: checksum no longer matches
    assert parse_all(bytes(bad_data) + GOLDEN_1) == parse_all(GOLDEN_1)


def test_false_header_inside_data_rescans_after_it() -> None:
    # a value of 19 inside the data, and a truncated frame whose "n" swallows the next real frame
    f = oi.encode_stream_frame([(7, 0), (43, 19 * 256 + 19), (44, 19)])
    truncated = GOLDEN_2[:6]
    parser = StreamParser(StreamParserConfig(IDS_2))
    out = parser.feed(truncated + f + GOLDEN_2)
    assert [x.raw for x in out] == [f, GOLDEN_2]
    parser = StreamParser()
    out = parser.feed(bytes([19, 200]) + f + GOLDEN_2 + bytes(200))  # n=200 false header: resolved later
    assert [x.raw for x in out] == [f, GOLDEN_2]


def test_text_polluted_stream() -> None:
    frames = [frame(CREATE2.stream_packets, s) for s in range(6)]
    data = frames[0] + frames[1][:9] + RESET_BANNER + frames[2] + b"\x13\x13 19 \x13" + frames[3] + frames[4] \
        + b"Roomba by iRobot!\r\n" + frames[5]
    for config in (StreamParserConfig(), StreamParserConfig(CREATE2.stream_packets)):
        parser = StreamParser(config)
        out = parser.feed(data)
        assert [f.raw for f in out] == [frames[i] for i in (0, 2, 3, 4, 5)]
        s = parser.stats
        assert s.good_frames == 5 and s.bad_frames >= 1
        assert s.junk_bytes + sum(len(f.raw) for f in out) + parser.pending == len(data)


def test_unknown_ids_and_wrong_id_list_are_rejected() -> None:
    unknown = bytearray([19, 2, 99, 0])
    unknown.append(oi.checksum(bytes(unknown)))
    assert parse_all(bytes(unknown)) == []
    # a valid frame, but not the requested packets
    assert parse_all(GOLDEN_1, IDS_2) == []
    assert len(parse_all(GOLDEN_1)) == 1


def test_decoded_frame_values_are_si() -> None:
    f = oi.encode_stream_frame([(19, -200), (20, 90), (22, 15600), (23, -1000), (35, 2), (21, 0)])
    (out,) = parse_all(f)
    assert out[19] == -0.2 and math.isclose(out[20], math.pi / 2)
    assert out[22] == 15.6 and out[23] == -1.0 and out[35] == "safe" and out[21] == "not_charging"


# --- property tests --------------------------------------------------------------------------------------------

@settings(max_examples=300, deadline=None)
@given(data=st.binary(max_size=600), chunks=st.lists(st.integers(1, 64), max_size=40),
       use_ids=st.booleans())
def test_random_bytes_never_raise_nor_accept_a_bad_checksum(data: bytes, chunks: list[int], use_ids: bool) -> None:
    parser = StreamParser(StreamParserConfig(IDS_2 if use_ids else None))
    out = []
    pos = 0
    for size in chunks + [len(data)]:
        out += parser.feed(data[pos:pos + size])
        pos += size
    for f in out:
        assert sum(f.raw) & 0xFF == 0
        assert data[f.start:f.start + len(f.raw)] == f.raw
        assert f.raw[0] == 19 and f.raw[1] == len(f.raw) - 3
    s = parser.stats
    assert s.good_frames == len(out)
    assert s.junk_bytes + sum(len(f.raw) for f in out) + parser.pending == len(data)


ID_LISTS = [IDS_2, (29, 13), CREATE2.stream_packets, (35,), (19, 20)]


@settings(max_examples=300, deadline=None)
@given(parts=st.lists(st.tuples(st.binary(max_size=40), st.integers(0, 10_000)), min_size=1, max_size=12),
       which=st.integers(0, len(ID_LISTS) - 1), use_ids=st.booleans(),
       chunk=st.integers(1, 50))
def test_valid_frames_interleaved_with_junk_are_recovered(parts: list[tuple[bytes, int]], which: int,
                                                          use_ids: bool, chunk: int) -> None:
    ids = ID_LISTS[which]
    data = bytearray()
    real: list[tuple[int, bytes]] = []
    for junk, seed in parts:
        data += junk
        f = frame(ids, seed)
        real.append((len(data), f))
        data += f
    data += bytes(200)  # the stream goes on: lets a false header that swallowed the last frame be resolved
    parser = StreamParser(StreamParserConfig(ids if use_ids else None))
    out = [f for k in range(0, len(data), chunk) for f in parser.feed(bytes(data[k:k + chunk]))]
    for f in out:
        assert sum(f.raw) & 0xFF == 0 and bytes(data[f.start:f.start + len(f.raw)]) == f.raw
    accepted = {(f.start, f.raw) for f in out}
    for start, raw in real:
        if (start, raw) in accepted:
            continue
        # the only way to lose a real frame: a checksum-valid, well-formed frame (made of junk and frame bytes
        # by chance) was accepted over it
        assert any(f.start < start + len(raw) and start < f.start + len(f.raw) for f in out), (start, raw)
