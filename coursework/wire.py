"""What crosses between a submission's process and the checks': data, never code or pickles.

A message is a JSON header and the raw bytes of the arrays it names. Values travel as data:
numbers, strings, lists, tuples, dicts, named tuples, numpy arrays and scalars, torch tensors,
numpy Generators (their PCG64 state), torch modules (class name, parameters, buffers) and a few
plain objects (Args, OUNoise: their fields). Anything else stays in the submission's process and
crosses as a handle, a number the checks use to ask about it (remote.py). The reading side
accepts only these forms, numeric dtypes, shapes that match their bytes and a bounded size: a
submission can send wrong values, never something that runs in the checks' process.

This file is copied into the submission's scratch folder: it holds no check and no expected value.
"""

import json
import struct

import numpy as np

MAX_MESSAGE = 512 * 2**20  # bytes of one message, header and arrays together
DTYPES = {"bool", "int8", "int16", "int32", "int64", "uint8", "uint16", "uint32", "uint64"}
DTYPES |= {"float16", "float32", "float64"}
PLAIN = ("Args", "OUNoise")  # objects that cross as their fields


class ProtocolError(Exception):
    """A message that is not one this module writes (the message says what is wrong)."""


class Plain:
    """An object that crossed as its fields (Args, OUNoise): attributes only."""

    def __init__(self, kind, fields):
        self.__dict__.update(fields)
        self._kind = kind

    def __repr__(self):
        return f"{self._kind}({', '.join(k for k in self.__dict__ if k != '_kind')})"


# ----------------------------------------------------------------- encoding (either side)


def encode(value, blobs, handle=None, depth=0):
    """A JSON-ready tree for value; array bytes go to blobs. handle(value) -> id for what does
    not cross as data (the submission's side); without it such a value is an error."""
    import torch

    if depth > 40:
        raise ProtocolError("nested too deep")
    nested = lambda v: encode(v, blobs, handle, depth + 1)  # noqa: E731
    if value is None or isinstance(value, (bool, str)):
        return value
    if isinstance(value, int) and not isinstance(value, bool):
        return value if abs(value) < 2**63 else {"big": str(value)}
    if isinstance(value, float):
        return value
    if isinstance(value, np.generic) and value.dtype.name in DTYPES:
        blobs.append(value.tobytes())
        return {"S": value.dtype.name, "b": len(blobs) - 1}
    if isinstance(value, np.ndarray) and value.dtype.name in DTYPES:
        blobs.append(np.ascontiguousarray(value).tobytes())
        return {"A": value.dtype.name, "shape": list(value.shape), "b": len(blobs) - 1}
    if torch.is_tensor(value) and str(value.dtype).removeprefix("torch.") in DTYPES:
        array = value.detach().cpu().contiguous().numpy()
        blobs.append(array.tobytes())
        return {"X": array.dtype.name, "shape": list(array.shape), "b": len(blobs) - 1}
    if isinstance(value, tuple) and hasattr(value, "_fields"):
        return {
            "N": type(value).__name__,
            "f": list(value._fields),
            "v": [nested(v) for v in value],
        }
    if isinstance(value, (list, tuple)):
        return {"L" if isinstance(value, list) else "T": [nested(v) for v in value]}
    if isinstance(value, dict):
        return {"D": [[nested(k), nested(v)] for k, v in value.items()]}
    if isinstance(value, np.random.Generator) and type(value.bit_generator).__name__ == "PCG64":
        return {"G": nested(value.bit_generator.state)}
    if isinstance(value, torch.nn.Module):
        return encode_module(value, nested)
    if type(value).__name__ in PLAIN and hasattr(value, "__dict__"):
        fields = {k: nested(v) for k, v in vars(value).items() if not k.startswith("_")}
        return {"P": type(value).__name__, "v": fields}
    if handle is None:
        raise ProtocolError(f"cannot send a {type(value).__name__}")
    return {"H": handle(value)}


def encode_module(module, nested):
    """A torch module as its class name, parameters, buffers, submodules and plain attributes."""
    attributes = {
        k: nested(v)
        for k, v in vars(module).items()
        if not k.startswith("_") and isinstance(v, (bool, int, float, str, tuple))
    }
    return {
        "M": type(module).__name__,
        "p": {k: nested(v.data) for k, v in module._parameters.items() if v is not None},
        "buf": {k: nested(v) for k, v in module._buffers.items() if v is not None},
        "c": {k: nested(v) for k, v in module._modules.items() if v is not None},
        "a": attributes,
    }


# ----------------------------------------------------------------- decoding


def array_of(tree, blobs):
    dtype = tree.get("A") or tree.get("X") or tree.get("S")
    if dtype not in DTYPES:
        raise ProtocolError(f"dtype {dtype!r}")
    index = tree.get("b")
    if not isinstance(index, int) or not 0 <= index < len(blobs):
        raise ProtocolError("array without its bytes")
    shape = tuple(tree.get("shape", ()))
    if not all(isinstance(n, int) and n >= 0 for n in shape):
        raise ProtocolError("shape")
    array = np.frombuffer(blobs[index], dtype=dtype)
    if array.size != int(np.prod(shape, dtype=np.int64)):
        raise ProtocolError("shape does not match the bytes")
    return array.reshape(shape).copy()


def decode(tree, blobs, handle=None, module_class=None, depth=0):
    """The value of an encoded tree. handle(id) makes the stand-in for a remote object,
    module_class(name) the class a module is rebuilt as (the reference's own, never the
    submission's); without them handles and modules are refused."""
    import torch

    if depth > 40:
        raise ProtocolError("nested too deep")
    nested = lambda t: decode(t, blobs, handle, module_class, depth + 1)  # noqa: E731
    if tree is None or isinstance(tree, (bool, str, int, float)):
        return tree
    if not isinstance(tree, dict) or len(tree) == 0:
        raise ProtocolError(f"unexpected {type(tree).__name__}")
    if "big" in tree:
        return int(str(tree["big"])[:40])
    if "S" in tree:
        return array_of({"S": tree["S"], "b": tree.get("b")}, blobs)[()]
    if "A" in tree:
        return array_of(tree, blobs)
    if "X" in tree:
        return torch.from_numpy(array_of(tree, blobs))
    if "N" in tree:
        name, fields = str(tree["N"]), [str(f) for f in tree["f"]]
        if not name.isidentifier() or not all(
            f.isidentifier() and not f.startswith("_") for f in fields
        ):
            raise ProtocolError("named tuple names")
        from collections import namedtuple

        return namedtuple(name, fields)(*[nested(v) for v in tree["v"]])
    if "L" in tree:
        return [nested(v) for v in tree["L"]]
    if "T" in tree:
        return tuple(nested(v) for v in tree["T"])
    if "D" in tree:
        return {nested(k): nested(v) for k, v in tree["D"]}
    if "G" in tree:
        state = nested(tree["G"])
        generator = np.random.Generator(np.random.PCG64())
        try:
            generator.bit_generator.state = state
        except (TypeError, ValueError, KeyError) as error:
            raise ProtocolError(f"generator state: {error}") from None
        return generator
    if "P" in tree and tree["P"] in PLAIN:
        return Plain(
            tree["P"], {str(k): nested(v) for k, v in tree["v"].items() if str(k).isidentifier()}
        )
    if "M" in tree and module_class is not None:
        return decode_module(tree, nested, module_class)
    if "H" in tree and handle is not None and isinstance(tree["H"], int):
        return handle(tree["H"])
    raise ProtocolError(f"unexpected form {sorted(tree)[:3]}")


def decode_module(tree, nested, module_class):
    """A module rebuilt from its data as an instance of module_class(its name): the class's
    own forward, the submission's numbers."""
    import torch

    cls = module_class(str(tree["M"]))
    module = cls.__new__(cls)
    torch.nn.Module.__init__(module)
    for name, value in tree.get("a", {}).items():
        if str(name).isidentifier():
            setattr(module, name, nested(value))
    for name, value in tree.get("c", {}).items():
        module.add_module(str(name), nested(value))
    for name, value in tree.get("p", {}).items():
        module.register_parameter(str(name), torch.nn.Parameter(nested(value)))
    for name, value in tree.get("buf", {}).items():
        module.register_buffer(str(name), nested(value))
    return module


# ----------------------------------------------------------------- framing


def send(stream, header, blobs=()):
    """One message: its header (JSON) and the arrays' bytes, each after its length."""
    data = json.dumps(header).encode()
    parts = [struct.pack("<QI", len(data), len(blobs)), data]
    for blob in blobs:
        parts += [struct.pack("<Q", len(blob)), blob]
    stream.write(b"".join(parts))
    stream.flush()


def read_exactly(stream, n):
    chunks, left = [], n
    while left:
        chunk = stream.read(min(left, 2**24))
        if not chunk:
            raise EOFError("the other side closed its end")
        chunks.append(chunk)
        left -= len(chunk)
    return b"".join(chunks)


def receive(stream):
    """(header, blobs) of one message; ProtocolError for one over MAX_MESSAGE or malformed."""
    size, count = struct.unpack("<QI", read_exactly(stream, 12))
    if size > MAX_MESSAGE or count > 100_000:
        raise ProtocolError(f"a message of {size} bytes, {count} arrays")
    try:
        header = json.loads(read_exactly(stream, size))
    except (ValueError, RecursionError):
        raise ProtocolError("a header that is not JSON") from None
    blobs, total = [], size
    for _ in range(count):
        (length,) = struct.unpack("<Q", read_exactly(stream, 8))
        total += length
        if total > MAX_MESSAGE:
            raise ProtocolError(f"a message over {MAX_MESSAGE} bytes")
        blobs.append(read_exactly(stream, length))
    return header, blobs
