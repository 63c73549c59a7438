"""The session log: readings encoded at whole millivolts, records round-tripped, and every
damaged or truncated line left out and reported while the rest is still read."""

import io
import json
import zlib

import numpy as np
import pytest

from irmap.sessionlog import FORMAT, VERSION, LogError, LogReader, LogWriter, Skipped, decode_mv, encode_mv, \
    read_records


# -- readings ---------------------------------------------------------------------------------
def test_whole_millivolts_round_trip_exactly():
    rng = np.random.default_rng(0)
    v = rng.integers(0, 65536, size=(2, 1200)) / 1000.0
    v[0, :2] = 0.0, 65.535                                    # both ends of the range
    back = decode_mv(encode_mv(v), v.shape)
    assert back.shape == (2, 1200) and np.array_equal(back, v)


def test_other_readings_come_back_to_the_nearest_millivolt():
    rng = np.random.default_rng(1)
    v = rng.uniform(0.0, 5.0, size=(3, 7))
    back = decode_mv(encode_mv(v), (3, 7))
    assert np.max(np.abs(back - v)) <= 0.0005 + 1e-12
    assert np.array_equal(back, np.round(v * 1000) / 1000)


def test_the_encoding_is_little_endian_uint16_millivolts():
    import base64

    assert base64.b64decode(encode_mv(np.array([0.001, 0.256]))) == bytes([1, 0, 0, 1])


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf, -0.001, 65.536, 100.0])
def test_readings_outside_the_wire_range_are_refused(bad):
    with pytest.raises(ValueError, match="0..65.535 V"):
        encode_mv(np.array([1.0, bad, 2.0]))


def test_decoding_checks_the_count_and_the_text():
    text = encode_mv(np.ones(6))
    assert decode_mv(text, (2, 3)).shape == (2, 3)
    with pytest.raises(ValueError, match="expected 8 readings, found 6"):
        decode_mv(text, (2, 4))
    with pytest.raises(ValueError):
        decode_mv("not base64!", (1,))


# -- records ----------------------------------------------------------------------------------
def records(n=6):
    rng = np.random.default_rng(2)
    out = [{"record": "header", "format": FORMAT, "version": VERSION, "seed": 4, "config": {"a": [1, 2.5]}}]
    for i in range(n):
        out.append({"record": "scan", "index": i, "odometry": [float(x) for x in rng.normal(size=3)],
                    "mean_mv": encode_mv(rng.uniform(0, 3, size=(2, 20))), "note": "é ü"})
    out.append({"record": "end", "steps": n})
    return out


def log_bytes(recs) -> bytes:
    buf = io.BytesIO()
    w = LogWriter(buf)
    for r in recs:
        w.write(r)
    return buf.getvalue()


def read(data: bytes):
    skipped = []
    return list(read_records(io.BytesIO(data), skipped)), skipped


def test_records_round_trip_and_each_line_carries_its_checksum():
    recs = records()
    data = log_bytes(recs)
    back, skipped = read(data)
    assert back == recs and skipped == []
    lines = data.split(b"\n")[:-1]
    assert len(lines) == len(recs)
    for line, rec in zip(lines, recs):
        crc, body = line.split(b" ", 1)
        assert int(crc, 16) == zlib.crc32(body) and len(crc) == 8
        assert json.loads(body) == rec


def test_a_writer_on_a_path_appends_and_a_reader_streams_it(tmp_path):
    path = tmp_path / "session.jsonl"
    recs = records(3)
    with LogWriter(path) as w:
        for r in recs[:2]:
            w.write(r, sync=True)
    with LogWriter(path) as w:                               # a second writer appends
        for r in recs[2:]:
            w.write(r)
    reader = LogReader(path)
    assert reader.header == recs[0]
    assert list(reader.records()) == recs[1:] and reader.skipped == []


def test_nan_is_not_written():
    with pytest.raises(ValueError):
        log_bytes([{"record": "scan", "x": float("nan")}])


def test_a_log_cut_anywhere_in_its_last_line_keeps_every_complete_record():
    recs = records(3)
    data = log_bytes(recs)
    start = data.rindex(b"\n", 0, len(data) - 1) + 1            # the last line's first byte
    n_lines = len(recs)
    for cut in range(start, len(data) + 1):
        back, skipped = read(data[:cut])
        if cut == len(data):
            assert back == recs and skipped == []
        elif cut == start:
            assert back == recs[:-1] and skipped == []
        else:
            assert back == recs[:-1], cut
            assert skipped == [Skipped(n_lines, start, "truncated (no end of line)")], cut


def test_a_log_cut_at_random_offsets_keeps_every_record_before_the_cut():
    recs = records(12)
    data = log_bytes(recs)
    ends = np.cumsum([len(line) + 1 for line in data.split(b"\n")[:-1]])      # byte after each line
    rng = np.random.default_rng(5)
    for cut in rng.integers(1, len(data), size=60):
        complete = int(np.searchsorted(ends, cut, side="right"))
        back, skipped = read(data[:cut])
        assert back == recs[:complete]
        if cut in ends:
            assert skipped == []
        else:
            assert skipped == [Skipped(complete + 1, int(ends[complete - 1]) if complete else 0,
                                       "truncated (no end of line)")]


def test_a_flipped_byte_in_a_middle_line_is_skipped_and_the_rest_still_read():
    recs = records(4)
    data = log_bytes(recs)
    lines = data.split(b"\n")[:-1]
    k = 2                                                     # the third line
    start = sum(len(line) + 1 for line in lines[:k])
    for i in range(len(lines[k])):
        if i == 8:                                            # the separating space
            continue
        bad = bytearray(data)
        bad[start + i] ^= 0x01
        back, skipped = read(bytes(bad))
        assert back == recs[:k] + recs[k + 1:], i
        assert skipped == [Skipped(k + 1, start, "checksum mismatch")], i


@pytest.mark.parametrize("line,reason", [
    (b"hello\n", "not a log line"),
    (b"0123abcd-{}\n", "not a log line"),
    (b"%08x not json\n" % zlib.crc32(b"not json"), "not JSON"),
    (b"%08x [1, 2]\n" % zlib.crc32(b"[1, 2]"), "not a record"),
    (b'%08x {"record": 3}\n' % zlib.crc32(b'{"record": 3}'), "not a record"),
    (b"zzzzzzzz {}\n", "checksum mismatch"),
])
def test_lines_that_are_not_records_are_skipped_with_their_reason(line, reason):
    recs = records(1)
    data = log_bytes(recs[:1]) + line + log_bytes(recs[1:])
    back, skipped = read(data)
    assert back == recs
    assert skipped == [Skipped(2, len(log_bytes(recs[:1])), reason)]


# -- what is not a log --------------------------------------------------------------------------
def test_the_reader_rejects_a_file_that_is_not_a_log(tmp_path):
    path = tmp_path / "notes.txt"
    path.write_text("seed: 0\nrobot: {}\n")
    with pytest.raises(LogError, match="notes.txt: not an irmap session log"):
        LogReader(path)
    with pytest.raises(LogError, match="missing.jsonl: no such log file"):
        LogReader(tmp_path / "missing.jsonl")
    other = tmp_path / "other.jsonl"
    other.write_bytes(log_bytes([{"record": "header", "format": "something-else", "version": 1}]))
    with pytest.raises(LogError, match="other.jsonl: not an irmap session log"):
        LogReader(other)


def test_the_reader_rejects_an_unknown_version_naming_the_file(tmp_path):
    path = tmp_path / "future.jsonl"
    path.write_bytes(log_bytes([{"record": "header", "format": FORMAT, "version": VERSION + 1}]))
    with pytest.raises(LogError, match=f"future.jsonl: session log version {VERSION + 1}; this irmap reads {VERSION}"):
        LogReader(path)


def test_a_log_error_is_a_value_error():
    assert issubclass(LogError, ValueError)
