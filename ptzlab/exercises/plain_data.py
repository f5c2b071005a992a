"""Plain data between the grader and a graded child process: JSON text, arrays as base64 bytes.

Used on both sides of the sandbox: the grader writes the cases with :func:`dumps` and reads a student's
outputs with :func:`loads`; the child (``runner.py``, which imports nothing of ptzlab) does the reverse.
This module imports only the standard library and NumPy so that it can be copied next to the runner.

What travels
    ``None``, ``bool``, ``int``, ``float`` (NaN and infinities too), ``str``, lists, tuples, dicts with
    string keys, NumPy scalars and arrays of booleans, integers or floats, and a *table*: a function
    known on a few inputs (``{"table": {"names": [...], "entries": [[args, value], ...]}}``), for a case argument that is a function.
    No pickle, no object arrays, no code: :func:`loads` builds only these types, and refuses text over
    ``max_bytes``, arrays over ``max_items`` entries and nesting deeper than :data:`MAX_DEPTH`.
"""

from __future__ import annotations

import base64
import json

import numpy as np

#: dtypes an array may have on the wire (booleans, integers, floats; never object or void).
DTYPES = frozenset(
    [
        "bool",
        "int8",
        "int16",
        "int32",
        "int64",
        "uint8",
        "uint16",
        "uint32",
        "uint64",
        "float16",
        "float32",
        "float64",
    ]
)
MAX_DEPTH = 32


class PlainDataError(ValueError):
    """A value that is not plain data, or text that does not decode to it."""


class Table:
    """A function known on a few inputs only: ``Table(entries)`` with ``entries = [(args, value), ...]``.

    Calling it with arguments equal (as float64 arrays) to one entry's returns a copy of its value;
    anything else raises ``ValueError``. The grader hands one to a student's function where a case
    argument is one of the package's functions (the package itself is not available to graded code).
    """

    def __init__(self, entries, names=()):
        self.entries = [(tuple(args), value) for args, value in entries]
        self.names = tuple(names)

    def __call__(self, *args, **kwargs):
        args += tuple(kwargs.pop(name) for name in self.names[len(args) :] if name in kwargs)
        if kwargs:
            raise TypeError(f"unexpected arguments {', '.join(kwargs)}")
        for known, value in self.entries:
            if len(known) == len(args) and all(_same(a, b) for a, b in zip(known, args)):
                return np.array(value, copy=True) if isinstance(value, np.ndarray) else value
        raise ValueError("this function is known only on the inputs of the case being graded")


def _same(a, b) -> bool:
    try:
        a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    except (TypeError, ValueError):
        return False
    return a.shape == b.shape and bool(np.array_equal(a, b))


def encode(value, depth: int = 0):
    """``value`` as JSON-ready Python objects (see the module docstring); :class:`PlainDataError` if not plain."""
    if depth > MAX_DEPTH:
        raise PlainDataError(f"nested deeper than {MAX_DEPTH} levels")
    if value is None or isinstance(value, (bool, str)):
        return value
    if isinstance(value, int):
        return {"int": str(value)} if abs(value) > 2**53 else value
    if isinstance(value, float):
        return value if np.isfinite(value) else {"float": repr(value)}
    if isinstance(value, np.generic) and not isinstance(value, np.ndarray):
        return {"scalar": _array(np.asarray(value))}
    if isinstance(value, np.ndarray):
        return {"array": _array(value)}
    if isinstance(value, (list, tuple)):
        items = [encode(v, depth + 1) for v in value]
        return {"tuple": items} if isinstance(value, tuple) else {"list": items}
    if isinstance(value, dict):
        if not all(isinstance(k, str) for k in value):
            raise PlainDataError("a dict with keys that are not strings")
        return {"dict": {k: encode(v, depth + 1) for k, v in value.items()}}
    if isinstance(value, Table):
        return {
            "table": {
                "names": list(value.names),
                "entries": [
                    [encode(list(args), depth + 1), encode(v, depth + 1)]
                    for args, v in value.entries
                ],
            }
        }
    if hasattr(value, "detach") and hasattr(value, "numpy"):  # a torch tensor
        return encode(value.detach().cpu().numpy(), depth)
    raise PlainDataError(
        f"a {type(value).__name__}, which is not plain data (numbers, arrays, lists)"
    )


def _array(arr: np.ndarray) -> dict:
    if arr.dtype.name not in DTYPES:
        raise PlainDataError(f"an array of dtype {arr.dtype}, not of numbers")
    data = np.ascontiguousarray(arr).astype(arr.dtype.newbyteorder("<"), copy=False).tobytes()
    return {
        "dtype": arr.dtype.name,
        "shape": list(arr.shape),
        "data": base64.b64encode(data).decode("ascii"),
    }


def dumps(value) -> str:
    """JSON text of ``value`` (:func:`encode`)."""
    return json.dumps(encode(value), allow_nan=False)


def loads(text, max_bytes: int = 64 << 20, max_items: int = 16 << 20):
    """The value :func:`dumps` wrote; :class:`PlainDataError` for anything else.

    Parameters
    ----------
    text : str or bytes
    max_bytes : int
        Longest text accepted.
    max_items : int
        Most array entries accepted, over all arrays together.
    """
    if len(text) > max_bytes:
        raise PlainDataError(f"more than {max_bytes} bytes")
    try:
        tree = json.loads(text)
    except (
        ValueError,
        RecursionError,
    ) as err:  # JSONDecodeError and too-long integers are ValueErrors
        raise PlainDataError(f"not JSON ({str(err)[:80]})") from None
    return decode(tree, max_items)


def decode(tree, max_items: int = 16 << 20):
    """The value of a JSON tree that :func:`encode` made (parsed already); :class:`PlainDataError` otherwise."""
    try:
        return _decode(tree, 0, [max_items])
    except RecursionError:
        raise PlainDataError("nested too deeply") from None


def _decode(node, depth: int, budget: list):
    if depth > MAX_DEPTH:
        raise PlainDataError(f"nested deeper than {MAX_DEPTH} levels")
    if node is None or isinstance(node, (bool, int, float, str)):
        return node
    if not isinstance(node, dict) or len(node) != 1:
        raise PlainDataError("not a value the grader writes or reads")
    ((kind, body),) = node.items()
    if kind == "int" and isinstance(body, str) and len(body) < 400:
        return int(body)
    if kind == "float" and body in ("nan", "inf", "-inf"):
        return float(body)
    if kind in ("scalar", "array") and isinstance(body, dict):
        arr = _decode_array(body, budget)
        return arr[()] if kind == "scalar" and arr.ndim == 0 else arr
    if kind in ("list", "tuple") and isinstance(body, list):
        items = [_decode(v, depth + 1, budget) for v in body]
        return tuple(items) if kind == "tuple" else items
    if kind == "dict" and isinstance(body, dict):
        return {k: _decode(v, depth + 1, budget) for k, v in body.items()}
    if (
        kind == "table"
        and isinstance(body, dict)
        and isinstance(body.get("entries"), list)
        and isinstance(body.get("names"), list)
        and all(isinstance(n, str) for n in body["names"])
    ):
        entries = []
        for entry in body["entries"]:
            if not (isinstance(entry, list) and len(entry) == 2):
                raise PlainDataError("a table entry that is not [args, value]")
            args = _decode(entry[0], depth + 1, budget)
            if not isinstance(args, list):
                raise PlainDataError("a table entry whose arguments are not a list")
            entries.append((args, _decode(entry[1], depth + 1, budget)))
        return Table(entries, body["names"])
    raise PlainDataError(f"an unknown kind of value {str(kind)[:40]!r}")


def _decode_array(body: dict, budget: list) -> np.ndarray:
    dtype, shape, data = body.get("dtype"), body.get("shape"), body.get("data")
    if (
        dtype not in DTYPES
        or not isinstance(data, str)
        or not isinstance(shape, list)
        or len(shape) > 32
        or not all(isinstance(n, int) and not isinstance(n, bool) and 0 <= n for n in shape)
    ):
        raise PlainDataError("a malformed array")
    count = 1
    for n in shape:
        count *= n
    budget[0] -= count
    if budget[0] < 0:
        raise PlainDataError("arrays larger than the grader accepts")
    dt = np.dtype(dtype).newbyteorder("<")
    if len(data) != 4 * ((count * dt.itemsize + 2) // 3):
        raise PlainDataError("an array whose data does not match its shape")
    try:
        raw = base64.b64decode(data, validate=True)
    except ValueError:
        raise PlainDataError("an array whose data is not base64") from None
    if len(raw) != count * dt.itemsize:
        raise PlainDataError("an array whose data does not match its shape")
    return np.frombuffer(raw, dtype=dt).astype(np.dtype(dtype)).reshape(shape)
