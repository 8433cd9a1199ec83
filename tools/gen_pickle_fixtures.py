#!/usr/bin/python3
"""Golden pickles for tests/io/pickle_test.cpp (run by hand: /usr/bin/python3 tools/gen_pickle_fixtures.py).

Writes tests/data/io/pickle_<case>_p<protocol>.pkl for cases the shared reference does not cover
(big-endian arrays, empty arrays, int keys, nested containers, large ints, unicode, bool/int/uint
arrays, numpy 2-style bytes), plus pickle_fixtures.json describing each value in plain JSON so the
C++ test needs no Python. Deterministic: no randomness.

It also verifies tests/data/io/cpp_written.pkl (written by the C++ pickle writer, see
pickle_test.cpp WriterMatchesCommittedNumpyVerifiedFile) with numpy, and records the result.
"""
import json, os, pickle, sys
import numpy as np

OUT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests", "data", "io")


def describe(v):
    """Plain-JSON description of a value, as the C++ test compares it."""
    if isinstance(v, (np.ndarray, np.generic)):  # before float: np.float64 subclasses float
        a = np.asarray(v)
        c = np.ascontiguousarray(a).astype(a.dtype.newbyteorder("<"))
        return {"t": "ndarray", "dtype": c.dtype.str, "shape": list(a.shape), "hex": c.tobytes().hex()}
    if v is None:
        return {"t": "None"}
    if isinstance(v, bool):
        return {"t": "bool", "v": bool(v)}
    if isinstance(v, int):
        return {"t": "int", "v": str(v)}
    if isinstance(v, float):
        return {"t": "float", "v": v.hex()}
    if isinstance(v, str):
        return {"t": "str", "v": v}
    if isinstance(v, bytes):
        return {"t": "bytes", "v": v.hex()}
    if isinstance(v, list):
        return {"t": "list", "v": [describe(e) for e in v]}
    if isinstance(v, tuple):
        return {"t": "tuple", "v": [describe(e) for e in v]}
    if isinstance(v, dict):
        return {"t": "dict", "v": [[k if isinstance(k, str) else {"int": k}, describe(e)] for k, e in v.items()]}
    raise TypeError(type(v))


def cases():
    f64 = np.arange(12, dtype=np.float64).reshape(3, 4) / 7.0
    return {
        "bigendian": {"a": f64.astype(">f8"), "b": np.arange(6, dtype=">i4").reshape(2, 3) - 3},
        "empty": {"e0": np.zeros((0, 72), np.float32), "e1": np.zeros((0,), np.float64), "s": b""},
        "mixed": {
            "ints": [0, 1, 255, 256, 65535, 65536, -1, -129, 2**31 - 1, -2**31, 2**40, -2**40, 2**63 - 1, -2**63],
            "floats": [0.0, -0.0, 1.5, 1e-300, float("inf")],
            "nested": ([1, (2, 3)], {"k": [None, True, False]}, (), []),
            "tuple4": (1, 2, 3, 4),
            "text": "h\u00e9llo \u2603 \U0001F600",
            "blob": bytes(range(256)) * 2,
            7: "int key",
            "bools": np.array([True, False, True]),
            "u8": np.arange(5, dtype=np.uint8),
            "i64": np.array([-(2**62), 0, 2**62], dtype=np.int64),
            "f16": np.array([0.5, -2.0, 65504.0], dtype=np.float16),
            "f32_3d_fortran": np.asfortranarray(np.arange(24, dtype=np.float32).reshape(2, 3, 4)),
            "np_f64": np.float64(3.25),
            "np_i64": np.int64(-7),
            "np_bool": np.bool_(True),
            "zero_d": np.array(2.5, dtype=np.float32),
        },
    }


def main():
    os.makedirs(OUT, exist_ok=True)
    meta = {"generator": "tools/gen_pickle_fixtures.py", "python": sys.version.split()[0],
            "numpy": np.__version__, "cases": {}}
    for name, obj in cases().items():
        for proto in (2, 3, 4, 5):
            fn = f"pickle_{name}_p{proto}.pkl"
            with open(os.path.join(OUT, fn), "wb") as f:
                pickle.dump(obj, f, protocol=proto)
        meta["cases"][name] = describe(obj)
    cpp = os.path.join(OUT, "cpp_written.pkl")
    if os.path.exists(cpp):
        with open(cpp, "rb") as f:
            v = pickle.load(f)
        meta["cpp_written_loaded_by_python"] = describe(v)
    with open(os.path.join(OUT, "pickle_fixtures.json"), "w") as f:
        json.dump(meta, f, indent=1, sort_keys=False)
    print("wrote", OUT)


if __name__ == "__main__":
    main()
