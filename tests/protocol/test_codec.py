"""The codec: arrays round-trip bit for bit, and hostile bytes are refused before they cost memory."""
import msgpack
import numpy as np
import pytest

from protocol import codec
from protocol.codec import ARRAY_EXT, ProtocolError, decode, encode

LIMIT = 1 << 20


def _ext(spec: dict) -> bytes:
    return msgpack.packb(msgpack.ExtType(ARRAY_EXT, msgpack.packb(spec)))


def _reject(data: bytes, code: str, max_bytes: int = LIMIT) -> ProtocolError:
    with pytest.raises(ProtocolError) as info:
        decode(data, max_bytes, "thing")
    assert info.value.reason_code == code, info.value
    assert str(info.value).startswith("thing: ")
    return info.value


@pytest.mark.parametrize("dtype", ["float32", "float64", "int64", "bool"])
@pytest.mark.parametrize("shape", [(), (0,), (7,), (3, 4), (2, 0, 5)])
def test_arrays_round_trip_bit_identical(dtype, shape):
    rng = np.random.default_rng(0)
    array = np.asarray(rng.standard_normal(shape) * 1e3).astype(dtype)
    out = decode(encode({"a": array, "nested": [array]}), LIMIT)
    for got in (out["a"], out["nested"][0]):
        assert got.dtype == array.dtype and got.shape == array.shape
        assert got.tobytes() == array.tobytes()
        assert got.flags.writeable


def test_special_floats_and_non_contiguous_arrays_survive():
    array = np.array([[np.nan, -np.inf, 0.0, -0.0], [1e-310, 5.0, np.inf, 2.0]])[:, ::2]
    got = decode(encode(array), LIMIT)
    assert got.tobytes() == np.ascontiguousarray(array).tobytes()


def test_big_endian_arrays_travel_little_endian():
    array = np.arange(5, dtype=">f8")
    got = decode(encode(array), LIMIT)
    assert got.dtype == np.dtype("<f8") and np.array_equal(got, array)


def test_arrays_travel_as_dtype_shape_bytes_map_not_lists():
    ext = msgpack.unpackb(encode(np.arange(3, dtype=np.int64)))
    assert isinstance(ext, msgpack.ExtType) and ext.code == ARRAY_EXT
    spec = msgpack.unpackb(ext.data)
    assert spec == {"dtype": "int64", "shape": [3], "data": np.arange(3, dtype="<i8").tobytes()}


@pytest.mark.parametrize("array", [np.zeros(2, np.int32), np.zeros(2, np.float16), np.array(["x"]),
                                   np.array([None], dtype=object)])
def test_encode_refuses_other_dtypes(array):
    with pytest.raises(TypeError, match="dtype"):
        encode(array)


def test_size_is_checked_before_decoding(monkeypatch):
    monkeypatch.setattr(codec, "_unpack", lambda *a: pytest.fail("decoded an oversize message"))
    error = _reject(b"\x00" * 101, "too_large", max_bytes=100)
    assert "101 bytes" in str(error) and "100" in str(error)


@pytest.mark.parametrize("data", [b"", b"\xc1", b"\x92\x01", encode({"a": [1, 2, 3]})[:-1], b"\xc0\xc0",
                                  b"\xff\xfe\xfd garbage"])
def test_garbage_truncated_and_trailing_bytes_are_undecodable(data):
    _reject(data, "undecodable")


@pytest.mark.parametrize("header", [b"\xdd\xff\xff\xff\xff", b"\xdf\xff\xff\xff\xff", b"\xdb\xff\xff\xff\xff",
                                    b"\xc6\xff\xff\xff\xff", b"\xc9\xff\xff\xff\xff\x01"])
def test_small_message_claiming_huge_lengths_is_refused(header):
    _reject(header, "undecodable")


def test_container_lengths_are_bounded():
    _reject(msgpack.packb(list(range(codec.MAX_CONTAINER_LEN + 1))), "undecodable")
    _reject(msgpack.packb({str(i): 0 for i in range(codec.MAX_CONTAINER_LEN + 1)}), "undecodable")


def test_deep_nesting_is_undecodable():
    _reject(b"\x91" * 5000 + b"\xc0", "undecodable")


def test_non_bytes_input_is_undecodable():
    _reject("text", "undecodable")


@pytest.mark.parametrize("name", ["int32", "float16", "object", "<f8", "O", 3])
def test_other_dtypes_are_refused_on_decode(name):
    _reject(_ext({"dtype": name, "shape": [1], "data": b"\x00" * 8}), "bad_dtype")


@pytest.mark.parametrize("shape, nbytes", [([2], 8), ([3], 32), ([2, 2], 24), ([2**40, 2**40], 8)])
def test_shape_must_match_byte_length(shape, nbytes):
    _reject(_ext({"dtype": "float64", "shape": shape, "data": b"\x00" * nbytes}), "bad_shape")


@pytest.mark.parametrize("shape", [[-1], "3", [1.0], [True], [1, 1, 1, 1, 1]])
def test_malformed_shapes_are_refused(shape):
    with pytest.raises(ProtocolError) as info:
        decode(_ext({"dtype": "float64", "shape": shape, "data": b"\x00" * 8}), LIMIT, "thing")
    assert info.value.reason_code in {"bad_shape", "undecodable"}


@pytest.mark.parametrize("spec", [{"dtype": "float64", "shape": [1]},
                                  {"dtype": "float64", "shape": [1], "data": b"\x00" * 8, "x": 1},
                                  {"dtype": "float64", "shape": [1], "data": "not bytes"}, [1, 2, 3]])
def test_malformed_array_maps_are_undecodable(spec):
    _reject(_ext(spec), "undecodable")


def test_unknown_ext_code_and_non_boolean_bytes_are_undecodable():
    _reject(msgpack.packb(msgpack.ExtType(7, b"xx")), "undecodable")
    _reject(_ext({"dtype": "bool", "shape": [2], "data": b"\x01\x02"}), "undecodable")
