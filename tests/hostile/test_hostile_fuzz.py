"""Fuzzing the GLB/glTF readers with seeded mutations of real models: no traceback, no hang, bounded memory.

Each case mutates a real file (bytes flipped in the JSON or BIN chunk, a JSON number
set to an extreme value with the container kept valid, a truncation, a chunk length
changed) and runs the command that reads it. The command must end with exit 0 or 2
(never 3, an internal error), one stderr line when it fails, within the test timeout
and under the harness's memory cap.
"""

from __future__ import annotations

import json
import random
import struct

import pytest

from .conftest import HUSKY

EXTREMES = [0, -1, 1, 3, 2 ** 31, 2 ** 32 + 1, 10 ** 12, -(10 ** 12), 1e308, -1e308, 1e-310, 0.5, "x", None, [], {}]


def _chunks(data: bytes):
    n = struct.unpack_from("<I", data, 12)[0]
    return json.loads(data[20:20 + n]), data[20 + n:]


def _pack(doc, rest: bytes) -> bytes:
    js = json.dumps(doc).encode()
    js += b" " * (-len(js) % 4)
    body = struct.pack("<I4s", len(js), b"JSON") + js + rest
    return struct.pack("<4sII", b"glTF", 2, 12 + len(body)) + body


def _numbers(node, path=()):
    """Every (path, value) of a number or small list in a JSON tree."""
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _numbers(v, path + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _numbers(v, path + (i,))
    elif isinstance(node, (int, float)) and not isinstance(node, bool):
        yield path, node


def _set(doc, path, value):
    for k in path[:-1]:
        doc = doc[k]
    doc[path[-1]] = value


def mutate(data: bytes, seed: int) -> bytes:
    """A deterministic mutant of the GLB ``data`` (the kind of mutation cycles with the seed)."""
    rng = random.Random(seed)
    kind = seed % 5
    if kind == 0:  # a JSON number set to an extreme, container kept valid
        doc, rest = _chunks(data)
        for _ in range(rng.randint(1, 3)):
            path, _ = rng.choice(list(_numbers(doc)))
            _set(doc, path, rng.choice(EXTREMES))
        return _pack(doc, rest)
    if kind == 1:  # bytes flipped inside the JSON chunk
        n = struct.unpack_from("<I", data, 12)[0]
        b = bytearray(data)
        for _ in range(rng.randint(1, 6)):
            b[20 + rng.randrange(n)] = rng.randrange(256)
        return bytes(b)
    if kind == 2:  # bytes flipped in the binary chunk (vertex, index and weight data)
        n = struct.unpack_from("<I", data, 12)[0]
        b = bytearray(data)
        for _ in range(rng.randint(1, 200)):
            b[28 + n + rng.randrange(len(data) - 28 - n)] = rng.randrange(256)
        return bytes(b)
    if kind == 3:  # truncated, header fixed up to match (so the reader gets past the container check)
        cut = rng.randrange(20, len(data))
        return data[:8] + struct.pack("<I", cut) + data[12:cut]
    b = bytearray(data)  # a chunk length or the header length changed
    off = rng.choice([8, 12, 20 + struct.unpack_from("<I", data, 12)[0]])
    struct.pack_into("<I", b, off, rng.choice([0, 4, 2 ** 31, 2 ** 32 - 4, struct.unpack_from("<I", data, off)[0] + 4]))
    return bytes(b)


@pytest.mark.timeout(120)
@pytest.mark.parametrize("seed", range(30))
def test_fit_survives_mutated_glb(hq, seed):
    mesh = hq.file("m.glb", mutate(HUSKY.read_bytes(), seed))
    hq.run_ok_or_refused("fit", mesh)


@pytest.mark.timeout(120)
@pytest.mark.parametrize("seed", range(30))
def test_animate_survives_mutated_rigged_glb(hq, seed):
    rig = hq.file("r.glb", mutate(hq.rigged.read_bytes(), 1000 + seed))
    hq.run_ok_or_refused("animate", rig, "-o", hq.tmp / "o.glb", "--duration", "0.5", "--fps", "10")


@pytest.mark.timeout(120)
@pytest.mark.parametrize("seed", range(15))
def test_keep_skeleton_rig_survives_mutated_rigged_glb(hq, seed):
    """``rig --keep-skeleton`` reads the artist rig with io.gltf_read (joints, weights, bind matrices)."""
    rig = hq.file("r.glb", mutate(hq.rigged.read_bytes(), 2000 + seed))
    hq.run_ok_or_refused("rig", rig, "--keep-skeleton", "-o", hq.tmp / "o.glb")


@pytest.mark.timeout(120)
@pytest.mark.parametrize("seed", range(10))
def test_gltf_text_reader_survives_mutated_json(hq, seed):
    """The same mutations on a .gltf (JSON with the buffer as a data URI)."""
    import base64

    doc, rest = _chunks(HUSKY.read_bytes())
    doc["buffers"] = [{"byteLength": len(rest) - 8,
                       "uri": "data:application/octet-stream;base64," + base64.b64encode(rest[8:]).decode()}]
    mutant, _ = _chunks(mutate(_pack(doc, b""), seed * 5))  # kind 0: numbers set to extremes
    hq.run_ok_or_refused("fit", hq.file("m.gltf", json.dumps(mutant)))


SHARED = ["fox/Fox.glb", "quaternius-farm-pug/Pug.glb", "quaternius-cow/Cow.glb"]


@pytest.mark.timeout(120)
@pytest.mark.parametrize("seed", range(15))
def test_fit_survives_mutated_shared_models(hq, models_dir, seed):
    """Other exporters' files (a CC BY rig, two parts, other scales) mutated the same ways."""
    src = models_dir / SHARED[seed % len(SHARED)]
    hq.run_ok_or_refused("fit", hq.file("m.glb", mutate(src.read_bytes(), 3000 + seed)))
