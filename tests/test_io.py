"""Tests of refit3d.io: every format from an independent writer here, bad input, atomic output.

The writers in this file build the bytes by hand (``struct`` / numpy), never with refit3d's own
writer or plyfile, so a reader bug cannot be mirrored by a writer bug.
"""

from __future__ import annotations

import json
import os
import re
import struct
import sys
from pathlib import Path

import numpy as np
import pytest

from refit3d import io
from refit3d.cli import main
from refit3d.errors import InputError

# ---------------------------------------------------------------------------- helpers

_PLY_TYPES = {"f4": "float", "f8": "double", "u1": "uchar", "i4": "int", "u4": "uint",
              "i2": "short", "f4b": "float32"}


def _cloud(n: int = 25, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).normal(size=(n, 3)) * [1.0, 2.0, 0.5] + [3.0, -1.0, 7.0]


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def _ply_bytes(
    fmt: str,
    vertex: dict[str, tuple[str, np.ndarray]],
    faces: list[list[int]] | None = None,
    extra: list[list[int]] | None = None,
) -> bytes:
    """A PLY file, by hand. `vertex` maps property name -> (numpy type code, values)."""
    n = len(next(iter(vertex.values()))[1])
    head = ["ply", f"format {fmt} 1.0", "comment written by test_io", f"element vertex {n}"]
    head += [f"property {_PLY_TYPES[t]} {name}" for name, (t, _) in vertex.items()]
    if faces is not None:
        head += [f"element face {len(faces)}", "property list uchar int vertex_indices"]
    if extra is not None:  # like the bunny's scanner grid: 0 or "1 i" per pixel
        head += [f"element range_grid {len(extra)}", "property list uchar int vertex_indices"]
    body = ("\n".join(head) + "\nend_header\n").encode("ascii")
    lists = (faces or []) + (extra or [])
    if fmt == "ascii":
        rows = []
        for i in range(n):
            rows.append(" ".join(repr(float(v[i])) if t[0] == "f" else str(int(v[i]))
                                 for t, v in vertex.values()))
        rows += [" ".join(str(x) for x in [len(f), *f]) for f in lists]
        return body + ("\n".join(rows) + "\n").encode("ascii")
    bo = "<" if fmt == "binary_little_endian" else ">"
    rec = np.empty(n, dtype=[(name, bo + t) for name, (t, _) in vertex.items()])
    for name, (_, v) in vertex.items():
        rec[name] = v
    body += rec.tobytes()
    for f in lists:
        body += struct.pack(f"{bo}B{len(f)}i", len(f), *f)
    return body


def _write(path: Path, data: bytes | str) -> Path:
    if isinstance(data, str):
        path.write_text(data, encoding="utf-8")
    else:
        path.write_bytes(data)
    return path


def _names(path: Path) -> str:
    return re.escape(str(path))


def _canonical_triangles(faces) -> np.ndarray:
    """Triangles as a sorted set, each rotated to start at its smallest index (orientation
    kept): mesh readers may order triangles and choose the start vertex as they like."""
    f = np.asarray(faces, dtype=np.int64)
    f = np.array([np.roll(t, -int(np.argmin(t))) for t in f]).reshape(-1, 3)
    return f[np.lexsort(f.T[::-1])]


def _assert_same_triangles(got, want) -> None:
    assert got is not None and np.asarray(got).dtype == np.int64
    np.testing.assert_array_equal(_canonical_triangles(got), _canonical_triangles(want))


# ---------------------------------------------------------------------------- PLY


@pytest.mark.parametrize("fmt", ["ascii", "binary_little_endian", "binary_big_endian"])
@pytest.mark.parametrize("ftype", ["f4", "f8"])
@pytest.mark.parametrize("with_faces", [False, True])
def test_ply_roundtrip(tmp_path, fmt, ftype, with_faces):
    pts = _cloud(30, seed=1)
    nrm = _unit(np.random.default_rng(2).normal(size=pts.shape))
    rgb = np.random.default_rng(3).integers(0, 256, size=pts.shape)
    vertex = {
        "x": (ftype, pts[:, 0]), "y": (ftype, pts[:, 1]), "z": (ftype, pts[:, 2]),
        "nx": (ftype, nrm[:, 0]), "ny": (ftype, nrm[:, 1]), "nz": (ftype, nrm[:, 2]),
        "red": ("u1", rgb[:, 0]), "green": ("u1", rgb[:, 1]), "blue": ("u1", rgb[:, 2]),
        "confidence": ("f4", np.linspace(0, 1, len(pts))),
    }
    faces = [[0, 1, 2], [2, 3, 4], [5, 6, 7, 8]] if with_faces else None
    f = _write(tmp_path / "frag.ply", _ply_bytes(fmt, vertex, faces))
    frag = io.read_fragment(f)
    want = pts.astype(ftype).astype(np.float64)
    assert frag.points.dtype == np.float64 and frag.points.shape == (30, 3)
    np.testing.assert_array_equal(frag.points, want)  # exact, in file order
    np.testing.assert_array_equal(frag.normals, nrm.astype(ftype).astype(np.float64))
    assert frag.name == "frag" and frag.file == "frag.ply"
    if with_faces:  # the quad is fan-triangulated
        np.testing.assert_array_equal(frag.faces, [[0, 1, 2], [2, 3, 4], [5, 6, 7], [5, 7, 8]])
        assert frag.faces.dtype == np.int64
    else:
        assert frag.faces is None


@pytest.mark.parametrize("fmt", ["ascii", "binary_little_endian", "binary_big_endian"])
def test_ply_without_normals_and_with_extra_element(tmp_path, fmt):
    """Bunny-like: only x y z, then a range_grid element of 0- or 1-entry lists."""
    pts = _cloud(12, seed=4)
    grid = [[], [0], [1], [], [], [2], *[[i] for i in range(3, 12)], []]
    vertex = {c: ("f4", pts[:, i]) for i, c in enumerate("xyz")}
    f = _write(tmp_path / "scan.ply", _ply_bytes(fmt, vertex, extra=grid))
    frag = io.read_fragment(f)
    np.testing.assert_array_equal(frag.points, pts.astype(np.float32).astype(np.float64))
    assert frag.normals is None and frag.faces is None


def test_ply_ascii_fast_path_matches_plyfile(tmp_path, monkeypatch):
    """ASCII point clouds are read without plyfile; the result must be plyfile's exactly."""
    pts = _cloud(40, seed=46) * 1e3
    nrm = _unit(_cloud(40, seed=47))
    vx = {"x": ("f4", pts[:, 0]), "y": ("f4", pts[:, 1]), "z": ("f8", pts[:, 2]),
          "intensity": ("u1", np.arange(40)), "nx": ("f4", nrm[:, 0]), "ny": ("f4", nrm[:, 1]),
          "nz": ("f4", nrm[:, 2])}
    f = _write(tmp_path / "a.ply", _ply_bytes("ascii", vx, extra=[[i] for i in range(40)]))
    fast = io.read_fragment(f)
    monkeypatch.setattr(io, "_read_ply_ascii_vertices", lambda p: None)
    slow = io.read_fragment(f)
    np.testing.assert_array_equal(fast.points, slow.points)
    np.testing.assert_array_equal(fast.normals, slow.normals)
    want = np.column_stack([pts[:, :2].astype(np.float32), pts[:, 2]])
    np.testing.assert_array_equal(fast.points, want)


def test_truncated_ascii_ply(tmp_path):
    pts = _cloud(20, seed=48)
    raw = _ply_bytes("ascii", {c: ("f4", pts[:, i]) for i, c in enumerate("xyz")})
    f = _write(tmp_path / "cut.ply", b"\n".join(raw.split(b"\n")[:-4]) + b"\n")
    with pytest.raises(InputError, match=f"^{_names(f)}: truncated PLY file"):
        io.read_fragment(f)


def test_ply_vertex_element_after_another_element(tmp_path):
    pts = _cloud(11, seed=5)
    head = (b"ply\nformat binary_little_endian 1.0\nelement camera 1\nproperty float f\n"
            b"element vertex 11\nproperty double x\nproperty double y\nproperty double z\n"
            b"end_header\n")
    f = _write(tmp_path / "c.ply", head + struct.pack("<f", 1.5) + pts.astype("<f8").tobytes())
    np.testing.assert_array_equal(io.read_fragment(f).points, pts)


def test_real_bunny_scan(bunny_dir):
    """The real Cyberware scan: ascii PLY with an obj_info header and a range_grid element."""
    f = bunny_dir / "bun000.ply"
    lines = f.read_text(encoding="ascii").splitlines()
    n = int(next(ln.split()[2] for ln in lines if ln.startswith("element vertex")))
    start = lines.index("end_header") + 1
    want = np.array([ln.split() for ln in lines[start:start + n]], dtype=np.float32)
    frag = io.read_fragment(f)
    assert frag.name == "bun000" and frag.points.shape == (n, 3) == (40256, 3)
    np.testing.assert_array_equal(frag.points, want.astype(np.float64))
    assert frag.faces is None and frag.normals is None


# ---------------------------------------------------------------------------- PCD


def _pcd_header(fields, sizes, types, counts, n, data):
    return ("# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\n"
            f"FIELDS {' '.join(fields)}\nSIZE {' '.join(map(str, sizes))}\n"
            f"TYPE {' '.join(types)}\nCOUNT {' '.join(map(str, counts))}\n"
            f"WIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA {data}\n")


def test_pcd_ascii(tmp_path):
    pts = _cloud(15, seed=6)
    inten = np.arange(15) * 10
    rows = "\n".join(f"{x!r} {y!r} {z!r} {i}"
                     for (x, y, z), i in zip(pts.tolist(), inten, strict=True))
    text = _pcd_header(["x", "y", "z", "intensity"], [4, 4, 4, 4], ["F", "F", "F", "U"],
                       [1, 1, 1, 1], 15, "ascii") + rows + "\n"
    frag = io.read_fragment(_write(tmp_path / "a.pcd", text))
    np.testing.assert_array_equal(frag.points, pts)
    assert frag.normals is None


def test_pcd_binary_with_rgb_normals_padding_and_counts(tmp_path):
    """PCL layout: x y z, packed rgb float, normals, a 2-count field, repeated '_' padding."""
    n = 20
    pts, nrm = _cloud(n, seed=7), _unit(_cloud(n, seed=8))
    rgb = np.random.default_rng(9).integers(0, 2**24, n).astype("<u4").view("<f4")
    rec = np.zeros(n, dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("p1", "<f4"),
                             ("rgb", "<f4"), ("nx", "<f4"), ("ny", "<f4"), ("nz", "<f4"),
                             ("p2", "<f4"), ("uv", "<i2", (2,))])
    rec["x"], rec["y"], rec["z"] = pts.T
    rec["rgb"] = rgb
    rec["nx"], rec["ny"], rec["nz"] = nrm.T
    rec["uv"] = np.arange(2 * n).reshape(n, 2)
    head = _pcd_header(["x", "y", "z", "_", "rgb", "normal_x", "normal_y", "normal_z", "_", "uv"],
                       [4] * 9 + [2], ["F"] * 9 + ["I"], [1] * 9 + [2], n, "binary")
    frag = io.read_fragment(_write(tmp_path / "b.pcd", head.encode() + rec.tobytes()))
    np.testing.assert_array_equal(frag.points, pts.astype(np.float32).astype(np.float64))
    np.testing.assert_array_equal(frag.normals, nrm.astype(np.float32).astype(np.float64))


def test_pcd_double_without_points_line(tmp_path):
    pts = _cloud(12, seed=10)
    head = (b"VERSION .7\nFIELDS x y z\nSIZE 8 8 8\nTYPE F F F\nWIDTH 4\nHEIGHT 3\n"
            b"DATA binary\n")
    frag = io.read_fragment(_write(tmp_path / "d.pcd", head + pts.astype("<f8").tobytes()))
    np.testing.assert_array_equal(frag.points, pts)


# ---------------------------------------------------------------------------- text


def test_xyz_whitespace_with_extra_columns(tmp_path):
    pts = _cloud(14, seed=11)
    text = "".join(f"{x!r}\t{y!r}   {z!r} 0.5 1 2\n" for x, y, z in pts.tolist())
    np.testing.assert_array_equal(io.read_fragment(_write(tmp_path / "a.xyz", text)).points, pts)


def test_csv_with_header_and_commas(tmp_path):
    pts = _cloud(14, seed=12)
    text = "x,y,z,label\n" + "".join(f"{x!r},{y!r},{z!r},sherd\n" for x, y, z in pts.tolist())
    np.testing.assert_array_equal(io.read_fragment(_write(tmp_path / "a.csv", text)).points, pts)


def test_txt_with_comments_blank_lines_crlf_and_bom(tmp_path):
    pts = _cloud(13, seed=13)
    x0, y0, z0 = pts[0].tolist()
    body = "".join(f"{x:.17g} {y:.17g} {z:.17g}\r\n" for x, y, z in pts[1:].tolist())
    text = f"# scanner export\r\n// units mm\r\n\r\n{x0!r} {y0!r} {z0!r}\r\n"
    raw = b"\xef\xbb\xbf" + (text + body + "\r\n").encode()
    frag = io.read_fragment(_write(tmp_path / "a.txt", raw))
    np.testing.assert_array_equal(frag.points, pts)
    raw = b"\xef\xbb\xbf" + (f"{x0!r} {y0!r} {z0!r}\r\n" + body).encode()
    frag = io.read_fragment(_write(tmp_path / "b.txt", raw))
    np.testing.assert_array_equal(frag.points, pts)  # the BOM must not drop the first point


def test_pts_with_count_line(tmp_path):
    pts = _cloud(16, seed=14)
    text = "16\n" + "".join(f"{x!r} {y!r} {z!r} -1204 87 95 101\n" for x, y, z in pts.tolist())
    np.testing.assert_array_equal(io.read_fragment(_write(tmp_path / "a.pts", text)).points, pts)


def test_text_scientific_notation(tmp_path):
    pts = _cloud(10, seed=15) * 1e-7
    text = "".join(f"{x:.17e} {y:+.17E} {z:.17e}\n" for x, y, z in pts.tolist())
    np.testing.assert_array_equal(io.read_fragment(_write(tmp_path / "a.xyz", text)).points, pts)


# ---------------------------------------------------------------------------- meshes


def test_obj_file_order_with_texture_normals_and_negative_indices(tmp_path):
    pts = _cloud(12, seed=16)
    lines = ["# exported", "mtllib x.mtl", "o sherd"]
    lines += [f"v {x!r} {y!r} {z!r}" for x, y, z in pts[:6].tolist()]
    lines += ["vt 0 0", "vt 1 0", "vt 0 1", "vn 0 0 1", "g part", "usemtl clay", "s 1",
              "f 1/1/1 2/2/1 3/3/1", "f 1/2/1 3/1/1 4/3/1", "f 4//1 5//1 6//1 2//1"]
    # vertices with colours
    lines += [f"v {x!r} {y!r} {z!r} 0.5 0.5 0.5" for x, y, z in pts[6:].tolist()]
    lines += ["f -1 -2 -3", "l 1 2"]  # point 12 is never referenced by a face
    frag = io.read_fragment(_write(tmp_path / "m.obj", "\n".join(lines) + "\n"))
    np.testing.assert_array_equal(frag.points, pts)  # not split by vt, not reordered
    _assert_same_triangles(frag.faces, [[0, 1, 2], [0, 2, 3], [3, 4, 5], [3, 5, 1], [11, 10, 9]])


def test_obj_with_several_materials_and_objects(tmp_path):
    """trimesh gives one part per material, each with the whole vertex list: no duplicates."""
    pts = _cloud(12, seed=51)
    lines = [f"v {x!r} {y!r} {z!r}" for x, y, z in pts.tolist()]
    lines += ["o a", "usemtl red", "f 1 2 3", "f 3 4 5", "o b", "usemtl blue", "f 6 7 8 9",
              "usemtl red", "f 10 11 12"]
    frag = io.read_fragment(_write(tmp_path / "mm.obj", "\n".join(lines) + "\n"))
    np.testing.assert_array_equal(frag.points, pts)
    _assert_same_triangles(frag.faces, [[0, 1, 2], [2, 3, 4], [5, 6, 7], [5, 7, 8], [9, 10, 11]])


def test_obj_mtllib_is_not_needed(tmp_path):
    """A missing or broken material library does not stop the geometry from being read."""
    pts = _cloud(10, seed=52)
    _write(tmp_path / "broken.mtl", _GARBAGE)
    text = "mtllib broken.mtl\nmtllib missing.mtl\nusemtl x\n"
    text += "".join(f"v {x!r} {y!r} {z!r}\n" for x, y, z in pts.tolist()) + "f 1 2 3\n"
    frag = io.read_fragment(_write(tmp_path / "t.obj", text))
    np.testing.assert_array_equal(frag.points, pts)
    np.testing.assert_array_equal(frag.faces, [[0, 1, 2]])


@pytest.mark.xfail(strict=True, reason="trimesh resolves a negative OBJ index from the end of "
                   "the file, not from the latest vertex")
def test_obj_relative_indices_before_more_vertices(tmp_path):
    pts = _cloud(12, seed=53)
    v = [f"v {x!r} {y!r} {z!r}" for x, y, z in pts.tolist()]
    text = "\n".join([*v[:3], "f -3 -2 -1", *v[3:]]) + "\n"
    frag = io.read_fragment(_write(tmp_path / "r.obj", text))
    np.testing.assert_array_equal(frag.faces, [[0, 1, 2]])


@pytest.mark.xfail(strict=True, reason="trimesh (maintain_order) drops the vertices after the "
                   "last one a face uses when faces have texture coordinates")
def test_obj_textured_with_trailing_unused_vertices(tmp_path):
    pts = _cloud(12, seed=54)
    text = "".join(f"v {x!r} {y!r} {z!r}\n" for x, y, z in pts.tolist())
    text += "vt 0 0\nvt 1 0\nvt 0 1\nf 1/1 2/2 3/3\n"
    np.testing.assert_array_equal(io.read_fragment(_write(tmp_path / "u.obj", text)).points, pts)


def test_obj_without_faces_gives_its_vertices(tmp_path):
    pts = _cloud(10, seed=17)
    text = "".join(f"v {x!r} {y!r} {z!r}\n" for x, y, z in pts.tolist())
    frag = io.read_fragment(_write(tmp_path / "p.obj", text))
    np.testing.assert_array_equal(frag.points, pts)
    assert frag.faces is None


def _stl_triangles(seed=18):
    v = _cloud(10, seed=seed).astype(np.float32).astype(np.float64)
    tris = np.array([[0, 1, 2], [2, 1, 3], [3, 4, 2], [5, 6, 7], [7, 8, 9], [9, 8, 0]])
    return v, tris


def test_stl_ascii_merges_repeated_vertices_in_first_appearance_order(tmp_path):
    v, tris = _stl_triangles()
    out = ["solid sherd"]
    for t in tris:
        out += ["  facet normal 0 0 1", "    outer loop"]
        out += ["      vertex {!r} {!r} {!r}".format(*v[i].tolist()) for i in t]
        out += ["    endloop", "  endfacet"]
    out.append("endsolid sherd")
    frag = io.read_fragment(_write(tmp_path / "a.stl", "\n".join(out) + "\n"))
    np.testing.assert_array_equal(frag.points, v)  # vertices appear first in order 0..9
    np.testing.assert_array_equal(frag.faces, tris)


def test_stl_binary_even_with_a_solid_header(tmp_path):
    v, tris = _stl_triangles(seed=19)
    raw = b"solid binary file that says solid".ljust(80, b" ") + struct.pack("<I", len(tris))
    for t in tris:
        raw += struct.pack("<3f", 0, 0, 1) + struct.pack("<9f", *v[t].ravel()) + b"\0\0"
    frag = io.read_fragment(_write(tmp_path / "b.stl", raw))
    np.testing.assert_array_equal(frag.points, v)
    np.testing.assert_array_equal(frag.faces, tris)


def test_off_with_comments_colours_and_polygons(tmp_path):
    pts = _cloud(10, seed=20)
    lines = ["COFF", "# made by hand", "", "10 3 0"]
    lines += [f"{x!r} {y!r} {z!r} 255 0 0 255" for x, y, z in pts.tolist()]
    lines += ["3 0 1 2", "4 3 4 5 6 0 255 0", "3 9 8 7  # last"]
    frag = io.read_fragment(_write(tmp_path / "m.off", "\n".join(lines) + "\n"))
    np.testing.assert_array_equal(frag.points, pts)
    _assert_same_triangles(frag.faces, [[0, 1, 2], [3, 4, 5], [3, 5, 6], [9, 8, 7]])


def test_off_counts_on_the_first_line(tmp_path):
    pts = _cloud(10, seed=21)
    text = "OFF 10 1 0\n" + "".join(f"{x!r} {y!r} {z!r}\n" for x, y, z in pts.tolist())
    text += "3 0 1 2\n"
    frag = io.read_fragment(_write(tmp_path / "n.off", text))
    np.testing.assert_array_equal(frag.points, pts)
    np.testing.assert_array_equal(frag.faces, [[0, 1, 2]])


# ---------------------------------------------------------------------------- npy


@pytest.mark.parametrize("dtype", ["<f4", ">f8", "<i4"])
def test_npy_roundtrip(tmp_path, dtype):
    pts = (_cloud(11, seed=22) * 100).astype(dtype)
    np.save(tmp_path / "a.npy", pts)
    frag = io.read_fragment(tmp_path / "a.npy")
    np.testing.assert_array_equal(frag.points, pts.astype(np.float64))
    assert frag.points.dtype == np.float64


def test_npy_extra_columns_ignored(tmp_path):
    arr = np.hstack([_cloud(11, seed=23), np.ones((11, 3))])
    np.save(tmp_path / "a.npy", arr)
    np.testing.assert_array_equal(io.read_fragment(tmp_path / "a.npy").points, arr[:, :3])


# ---------------------------------------------------------------------------- our writers


def test_write_ply_read_back_with_colours(tmp_path):
    pts = _cloud(40, seed=24)
    rgb = np.random.default_rng(25).integers(0, 256, size=(40, 3)).astype(np.uint8)
    out = tmp_path / "sub" / "out.ply"
    io.write_ply(out, pts, colors=rgb)
    np.testing.assert_array_equal(io.read_fragment(out).points, pts)  # doubles: exact
    raw = out.read_bytes()  # check the layout independently of any PLY library
    end = raw.index(b"end_header\n") + len(b"end_header\n")
    header = raw[:end].decode()
    assert "format binary_little_endian 1.0" in header and "element vertex 40" in header
    rec = np.frombuffer(raw[end:], dtype=[("x", "<f8"), ("y", "<f8"), ("z", "<f8"),
                                          ("r", "u1"), ("g", "u1"), ("b", "u1")])
    assert len(rec) == 40
    np.testing.assert_array_equal(np.column_stack([rec["x"], rec["y"], rec["z"]]), pts)
    np.testing.assert_array_equal(np.column_stack([rec["r"], rec["g"], rec["b"]]), rgb)


def test_write_ply_without_colours_and_bad_colours(tmp_path):
    pts = _cloud(12, seed=26)
    io.write_ply(tmp_path / "a.ply", pts)
    np.testing.assert_array_equal(io.read_fragment(tmp_path / "a.ply").points, pts)
    with pytest.raises(InputError, match=r"colors: expected shape \(12, 3\), got \(11, 3\)"):
        io.write_ply(tmp_path / "b.ply", pts, colors=np.zeros((11, 3)))
    assert not (tmp_path / "b.ply").exists()


def _ply_colours(path: Path) -> np.ndarray:
    raw = path.read_bytes()
    end = raw.index(b"end_header\n") + len(b"end_header\n")
    rec = np.frombuffer(raw[end:], dtype=[("p", "<f8", (3,)), ("c", "u1", (3,))])
    return rec["c"]


def test_write_ply_float_and_out_of_range_colours(tmp_path):
    pts = _cloud(4, seed=27)
    io.write_ply(tmp_path / "f.ply", pts, colors=[[0, 0.5, 1]] * 4)  # matplotlib-style floats
    np.testing.assert_array_equal(_ply_colours(tmp_path / "f.ply"), [[0, 128, 255]] * 4)
    io.write_ply(tmp_path / "i.ply", pts, colors=[[-5, 300, 7]] * 4)  # ints are clipped
    np.testing.assert_array_equal(_ply_colours(tmp_path / "i.ply"), [[0, 255, 7]] * 4)
    with pytest.raises(InputError, match="^colors: expected finite numeric RGB values$"):
        io.write_ply(tmp_path / "n.ply", pts, colors=[[np.nan, 0, 0]] * 4)


def test_write_json_numpy_values(tmp_path):
    obj = {"a": np.arange(3), "b": np.float32(0.5), "c": np.int64(7), "d": [1, "x"]}
    io.write_json(tmp_path / "r.json", obj)
    assert json.loads((tmp_path / "r.json").read_text()) == {"a": [0, 1, 2], "b": 0.5, "c": 7,
                                                             "d": [1, "x"]}


def test_read_polyline_keeps_order(tmp_path):
    t = np.linspace(0, 2 * np.pi, 9, endpoint=False)
    pts = np.column_stack([np.cos(t), np.sin(t), 0.1 * t])[::-1]
    f = _write(tmp_path / "c.xyz", "".join(f"{x!r} {y!r} {z!r}\n" for x, y, z in pts.tolist()))
    np.testing.assert_array_equal(io.read_polyline(f), pts)


# ---------------------------------------------------------------------------- folders


def test_read_folder_sorted_and_skips_non_fragments(tmp_path):
    clouds = {name: _cloud(10 + i, seed=30 + i) for i, name in enumerate(["b", "a", "c10", "c2"])}
    np.save(tmp_path / "b.npy", clouds["b"])
    _write(tmp_path / "a.xyz", "".join(f"{x!r} {y!r} {z!r}\n" for x, y, z in clouds["a"].tolist()))
    for name in ("c10", "c2"):
        vx = {c: ("f8", clouds[name][:, i]) for i, c in enumerate("xyz")}
        _write(tmp_path / f"{name}.PLY", _ply_bytes("binary_little_endian", vx))
    _write(tmp_path / "README.md", "# fragments\n")
    _write(tmp_path / "ground_truth.json", "{}\n")
    _write(tmp_path / "._a.ply", b"\0\5\26\7 mac resource fork")  # hidden: skipped
    (tmp_path / "sub.ply").mkdir()  # a folder is not a file
    frags = io.read_folder(tmp_path, min_fragments=2)
    assert [f.file for f in frags] == ["a.xyz", "b.npy", "c10.PLY", "c2.PLY"]
    for f in frags:
        np.testing.assert_array_equal(f.points, clouds[f.name])


# ---------------------------------------------------------------------------- bad input


def test_missing_file(tmp_path):
    f = tmp_path / "nope.ply"
    with pytest.raises(InputError, match=f"^{_names(f)}: no such file$"):
        io.read_fragment(f)


def test_unknown_extension(tmp_path):
    f = _write(tmp_path / "a.las", b"LASF")
    with pytest.raises(InputError, match=f"^{_names(f)}: unknown extension '.las' \\(expected"):
        io.read_fragment(f)


def test_folder_given_as_file(tmp_path):
    with pytest.raises(InputError, match=f"^{_names(tmp_path)}: is a folder"):
        io.read_fragment(tmp_path)


_GARBAGE = bytes(range(256)) * 4  # has NUL bytes, is not text
# trimesh, given bytes that are not UTF-8, imports the optional charset_normalizer
_NOT_TEXT = ("unreadable mesh \\((.*; )?not UTF-8 text \\(binary or corrupt data\\?\\) and "
             "trimesh needs the optional module 'charset_normalizer', which is not installed, to "
             "try other encodings\\)$")


@pytest.fixture
def without_charset_normalizer(monkeypatch):
    """Make the optional module missing whether or not it is installed here."""
    monkeypatch.setitem(sys.modules, "charset_normalizer", None)


@pytest.mark.usefixtures("without_charset_normalizer")
@pytest.mark.parametrize(("ext", "message"), [
    (".ply", "not a valid PLY file"),
    (".pcd", "PCD header"),
    (".obj", _NOT_TEXT),
    (".stl", "unreadable mesh \\(Binary STL has incorrect length in header: "  # 84-byte header
             f"{len(_GARBAGE) - 84} vs {50 * struct.unpack('<I', _GARBAGE[80:84])[0]}; "
             + _NOT_TEXT[len("unreadable mesh \\((.*; )?"):]),
    (".off", _NOT_TEXT),
    (".npy", "not a .npy file \\(no NUMPY magic"),
    (".xyz", "not a text file of x y z lines \\(binary data\\)"),
    (".csv", "not a text file of x y z lines \\(binary data\\)"),
])
def test_garbage_file(tmp_path, ext, message):
    f = _write(tmp_path / f"junk{ext}", _GARBAGE)
    with pytest.raises(InputError, match=f"^{_names(f)}: ({message})"):
        io.read_fragment(f)


@pytest.mark.parametrize("ext", [".ply", ".pcd", ".stl", ".npy", ".off", ".xyz", ".obj"])
def test_empty_file(tmp_path, ext):
    f = _write(tmp_path / f"empty{ext}", b"")
    with pytest.raises(InputError, match=f"^{_names(f)}: empty file$"):
        io.read_fragment(f)


@pytest.mark.parametrize("fmt", ["binary_little_endian", "binary_big_endian"])
def test_truncated_binary_ply(tmp_path, fmt):
    pts = _cloud(20, seed=40)
    raw = _ply_bytes(fmt, {c: ("f4", pts[:, i]) for i, c in enumerate("xyz")})
    f = _write(tmp_path / "cut.ply", raw[:-5])
    with pytest.raises(InputError, match=f"^{_names(f)}: truncated PLY file .*end-of-file"):
        io.read_fragment(f)


def test_ply_without_xyz_and_bad_face_index(tmp_path):
    f = _write(tmp_path / "q.ply", _ply_bytes("ascii", {"u": ("f4", np.zeros(12))}))
    with pytest.raises(InputError, match=f"^{_names(f)}: PLY vertices lack x, y, z"):
        io.read_fragment(f)
    pts = _cloud(12, seed=41)
    vx = {c: ("f4", pts[:, i]) for i, c in enumerate("xyz")}
    f = _write(tmp_path / "r.ply", _ply_bytes("ascii", vx, faces=[[0, 1, 12]]))
    with pytest.raises(InputError, match=f"^{_names(f)}: a face refers to vertex index 12 "
                                         "\\(0-based\\) but the file has 12 vertices$"):
        io.read_fragment(f)


@pytest.mark.parametrize(("text", "message"), [
    # trimesh reports neither line numbers nor the offending text
    ("v 1 2\n", "unreadable mesh \\(trimesh read vertices of 2 coordinates, expected x y z\\)"),
    ("v 1 2\nv 1 2 3\n" * 6,
     "unreadable mesh \\(trimesh read vertices of 2 coordinates, expected x y z\\)"),
    ("v 1 2 3\nv 1 2 x\n", "unreadable mesh \\(ValueError: .+\\)"),
    ("v 1 2 3\nf 1 2 x\n", "unreadable mesh \\(ValueError: .+\\)"),
    ("v 1 2 3\nv 1 2 4\nv 1 2 5\nf 1 2 4\n", "unreadable mesh \\(IndexError: index 3 is out of "
     "bounds .+\\)"),
    ("# no vertices\nhello\n",
     "unreadable mesh \\(trimesh found no vertices: empty, or not a .obj file\\)"),
])
def test_bad_obj(tmp_path, text, message):
    f = _write(tmp_path / "bad.obj", text)
    with pytest.raises(InputError, match=f"^{_names(f)}: {message}$"):
        io.read_fragment(f)


def test_ply_count_larger_than_the_file(tmp_path):
    for fmt, data in [("ascii", b"1 2 3\n"), ("binary_little_endian", b"\0" * 12)]:
        f = _write(tmp_path / f"{fmt}.ply", (f"ply\nformat {fmt} 1.0\nelement vertex "
                                             "1000000000000\nproperty float x\nproperty float y\n"
                                             "property float z\nend_header\n").encode() + data)
        with pytest.raises(InputError, match=f"^{_names(f)}: truncated PLY file"):
            io.read_fragment(f)
    f = _write(tmp_path / "mesh.ply", b"ply\nformat ascii 1.0\nelement vertex 1000000000000\n"
               b"property float x\nproperty float y\nproperty float z\nelement face 1\n"
               b"property list uchar int vertex_indices\nend_header\n1 2 3\n")
    with pytest.raises(InputError, match=f"^{_names(f)}: (truncated PLY file|the sizes declared)"):
        io.read_fragment(f)


def test_truncated_pcd(tmp_path):
    pts = _cloud(20, seed=42)
    head = _pcd_header(list("xyz"), [4] * 3, ["F"] * 3, [1] * 3, 20, "binary").encode()
    f = _write(tmp_path / "b.pcd", head + pts.astype("<f4").tobytes()[:-4])
    with pytest.raises(InputError, match=f"^{_names(f)}: PCD declares 20 points but the binary "
                                         "data is truncated"):
        io.read_fragment(f)
    text = _pcd_header(list("xyz"), [4] * 3, ["F"] * 3, [1] * 3, 20, "ascii")
    text += "".join(f"{x} {y} {z}\n" for x, y, z in pts[:19].tolist())
    f = _write(tmp_path / "a.pcd", text)
    with pytest.raises(InputError, match=f"^{_names(f)}: PCD declares 20 points but the data is "
                                         "truncated"):
        io.read_fragment(f)


def test_pcd_unsupported_and_incomplete(tmp_path):
    head = _pcd_header(list("xyz"), [4] * 3, ["F"] * 3, [1] * 3, 20, "binary_compressed")
    f = _write(tmp_path / "c.pcd", head.encode() + b"\0" * 40)
    with pytest.raises(InputError, match=f"^{_names(f)}: PCD DATA 'binary_compressed' is not"):
        io.read_fragment(f)
    f = _write(tmp_path / "d.pcd", "FIELDS x y z\nDATA ascii\n1 2 3\n")
    with pytest.raises(InputError, match=f"^{_names(f)}: PCD header incomplete"):
        io.read_fragment(f)
    f = _write(tmp_path / "e.pcd", _pcd_header(list("abc"), [4] * 3, ["F"] * 3, [1] * 3, 1,
                                                "ascii") + "1 2 3\n")
    with pytest.raises(InputError, match=f"^{_names(f)}: PCD has no x, y, z fields"):
        io.read_fragment(f)


def test_truncated_stl_and_off(tmp_path):
    v, tris = _stl_triangles()
    raw = b"\0" * 80 + struct.pack("<I", len(tris))
    for t in tris:
        raw += struct.pack("<12f", 0, 0, 1, *v[t].ravel()) + b"\0\0"
    f = _write(tmp_path / "cut.stl", raw[:-30])
    # trimesh says the binary size is wrong (270 data bytes, 6 x 50 declared), then fails to
    # read the bytes as ASCII STL
    with pytest.MonkeyPatch.context() as mp:
        mp.setitem(sys.modules, "charset_normalizer", None)
        with pytest.raises(InputError, match=f"^{_names(f)}: unreadable mesh \\(Binary STL has "
                                             "incorrect length in header: 270 vs 300; not UTF-8"):
            io.read_fragment(f)
    f = _write(tmp_path / "cut.off", "OFF\n12 0 0\n" + "1 2 3\n" * 11)
    with pytest.raises(InputError, match=f"^{_names(f)}: unreadable mesh \\(ValueError: cannot "
                                         "reshape array of size 33 into shape \\(12,\\s*3\\)\\)$"):
        io.read_fragment(f)


def test_bad_off_and_stl(tmp_path):
    f = _write(tmp_path / "i.off", "OFF\n12 1 0\n" + "1 2 3\n" * 12 + "3 0 1 12\n")
    with pytest.raises(InputError, match=f"^{_names(f)}: unreadable mesh \\(ValueError: OFF file "
                                         "has a face index outside the range of its vertices\\)$"):
        io.read_fragment(f)
    f = _write(tmp_path / "h.off", "1 2 3\n" * 12)  # no OFF header
    with pytest.raises(InputError, match=f"^{_names(f)}: unreadable mesh \\(ValueError: "):
        io.read_fragment(f)
    f = _write(tmp_path / "t.stl", "solid s\n facet normal 0 0 1\n  outer loop\n"
               "   vertex 1 2 3\n   vertex 4 5 6\n  endloop\n endfacet\nendsolid s\n")
    with pytest.raises(InputError, match=f"^{_names(f)}: unreadable mesh \\(ValueError: .+\\)$"):
        io.read_fragment(f)
    f = _write(tmp_path / "e.stl", b"\0" * 80 + struct.pack("<I", 0))  # valid, no triangles
    with pytest.raises(InputError, match=f"^{_names(f)}: unreadable mesh \\(trimesh found no "
                                         "vertices: empty, or not a .stl file\\)$"):
        io.read_fragment(f)


def test_any_trimesh_failure_becomes_input_error(tmp_path, monkeypatch):
    import trimesh

    def broken(*args, **kwargs):
        raise AssertionError("internal check failed")

    monkeypatch.setattr(trimesh, "load_scene", broken)
    f = _write(tmp_path / "a.off", "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n")
    with pytest.raises(InputError, match=f"^{_names(f)}: unreadable mesh \\(AssertionError: "
                                         "internal check failed\\)$"):
        io.read_fragment(f)


def test_missing_optional_module_other_than_charset(tmp_path, monkeypatch):
    import trimesh

    def needs_module(*args, **kwargs):
        import refit3d_no_such_module  # noqa: F401

    monkeypatch.setattr(trimesh, "load_scene", needs_module)
    f = _write(tmp_path / "a.stl", "solid x\nendsolid x\n")
    with pytest.raises(InputError, match=f"^{_names(f)}: unreadable mesh \\(trimesh needs the "
                                         "optional module 'refit3d_no_such_module', which is not "
                                         "installed\\)$"):
        io.read_fragment(f)


@pytest.mark.parametrize("content", ["# only a comment\n", "x y z\n", "3\n", "\n\n"])
def test_zero_points(tmp_path, content):
    f = _write(tmp_path / "z.xyz", content)
    with pytest.raises(InputError, match=f"^{_names(f)}: contains no points$"):
        io.read_fragment(f)


def test_zero_points_ply_and_npy(tmp_path):
    f = _write(tmp_path / "z.ply", _ply_bytes("binary_little_endian",
                                              {c: ("f4", np.zeros(0)) for c in "xyz"}))
    with pytest.raises(InputError, match=f"^{_names(f)}: contains no points$"):
        io.read_fragment(f)
    np.save(tmp_path / "z.npy", np.zeros((0, 3)))
    with pytest.raises(InputError, match=f"^{_names(tmp_path / 'z.npy')}: contains no points$"):
        io.read_fragment(tmp_path / "z.npy")


def test_fewer_points_than_needed(tmp_path):
    f = _write(tmp_path / "few.xyz", "".join(f"{i} 0 {i * i}\n" for i in range(5)))
    with pytest.raises(InputError, match=f"^{_names(f)}: has 5 points, at least 10 are needed$"):
        io.read_fragment(f)  # the default MIN_FRAGMENT_POINTS
    with pytest.raises(InputError, match=f"^{_names(f)}: has 5 points, at least 6 are needed$"):
        io.read_fragment(f, min_points=6)
    assert len(io.read_fragment(f, min_points=5).points) == 5


@pytest.mark.parametrize("bad", ["nan", "inf", "-Infinity"])
def test_nan_inf_text(tmp_path, bad):
    rows = [f"{i} {i + 1} {i + 2}" for i in range(12)]
    rows[7] = f"7 {bad} 9"
    f = _write(tmp_path / "n.xyz", "\n".join(rows))
    with pytest.raises(InputError, match=f"^{_names(f)}: 1 point\\(s\\) have NaN or infinite "
                                         "coordinates \\(first at index 7\\)$"):
        io.read_fragment(f)


def test_nan_inf_binary(tmp_path):
    pts = _cloud(12, seed=43)
    pts[3, 2], pts[9, 0] = np.inf, np.nan
    f = _write(tmp_path / "n.ply", _ply_bytes("binary_big_endian",
                                              {c: ("f8", pts[:, i]) for i, c in enumerate("xyz")}))
    with pytest.raises(InputError, match=f"^{_names(f)}: 2 point\\(s\\) have NaN or infinite "
                                         "coordinates \\(first at index 3\\)$"):
        io.read_fragment(f)
    np.save(tmp_path / "n.npy", pts)
    with pytest.raises(InputError, match=f"^{_names(tmp_path / 'n.npy')}: 2 point\\(s\\) have NaN"):
        io.read_fragment(tmp_path / "n.npy")


@pytest.mark.parametrize(("shape", "shown"), [((12, 2), r"\(12, 2\)"), ((12,), r"\(12,\)"),
                                              ((4, 3, 3), r"\(4, 3, 3\)")])
def test_wrong_dimensionality_npy(tmp_path, shape, shown):
    np.save(tmp_path / "w.npy", np.ones(shape))
    f = tmp_path / "w.npy"
    with pytest.raises(InputError, match=f"^{_names(f)}: expected an array of shape \\(N, 3\\), "
                                         f"got {shown}$"):
        io.read_fragment(f)


def test_wrong_dimensionality_text(tmp_path):
    f = _write(tmp_path / "w.xyz", "".join(f"{i} {i}\n" for i in range(12)))
    with pytest.raises(InputError, match=f"^{_names(f)}: line 1 has 2 value\\(s\\), expected "
                                         "x y z$"):
        io.read_fragment(f)


def test_two_values_before_three_column_data(tmp_path):
    f = _write(tmp_path / "t.xyz", "1 2\n" + "".join(f"{i} 0 1\n" for i in range(12)))
    with pytest.raises(InputError, match=f"^{_names(f)}: line 1 has 2 value\\(s\\), expected "
                                         "x y z$"):
        io.read_fragment(f)


def test_text_uniform_and_ragged_columns_agree(tmp_path):
    """The vectorized path (uniform numeric columns) and the line-by-line one give the same."""
    pts = _cloud(30, seed=44)
    lines = [f"{x!r} {y!r} {z!r}" for x, y, z in pts.tolist()]
    uniform = _write(tmp_path / "u.xyz", "X Y Z\n" + "\n".join(lines) + "\n\n")
    ragged = [ln + (" 7 8" if i % 3 else " label") for i, ln in enumerate(lines)]
    ragged.insert(10, "# a comment in the middle")
    ragged = _write(tmp_path / "r.xyz", "X Y Z\n" + "\n".join(ragged) + "\n")
    np.testing.assert_array_equal(io.read_fragment(uniform).points, pts)
    np.testing.assert_array_equal(io.read_fragment(ragged).points, pts)


def test_non_numeric_line_after_data(tmp_path):
    f = _write(tmp_path / "t.xyz", "".join(f"{i} 0 1\n" for i in range(12)) + "oops here\n")
    with pytest.raises(InputError, match=f"^{_names(f)}: line 13 is not numeric: 'oops here'$"):
        io.read_fragment(f)


def test_npy_structured_xyz(tmp_path):
    pts = _cloud(11, seed=45)
    rec = np.zeros(11, dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("i", "u1")])
    rec["x"], rec["y"], rec["z"] = pts.T
    np.save(tmp_path / "s.npy", rec)
    np.testing.assert_array_equal(io.read_fragment(tmp_path / "s.npy").points,
                                  pts.astype(np.float32).astype(np.float64))


def test_npz_named_npy(tmp_path):
    np.savez(tmp_path / "z.npz", a=_cloud(11))
    f = (tmp_path / "z.npz").rename(tmp_path / "z.npy")
    with pytest.raises(InputError, match=f"^{_names(f)}: not a .npy file"):
        io.read_fragment(f)


def test_npy_object_array(tmp_path):
    np.save(tmp_path / "o.npy", np.array([{"a": 1}] * 3, dtype=object), allow_pickle=True)
    with pytest.raises(InputError, match=f"^{_names(tmp_path / 'o.npy')}: not a plain numeric"):
        io.read_fragment(tmp_path / "o.npy")


def test_duplicate_fragment_names(tmp_path):
    np.save(tmp_path / "b.npy", _cloud(12))
    _write(tmp_path / "a.ply", _ply_bytes("ascii", {c: ("f4", np.zeros(12)) for c in "xyz"}))
    _write(tmp_path / "a.xyz", "1 2 3\n" * 12)
    with pytest.raises(InputError, match=f"^{_names(tmp_path)}: duplicate fragment name 'a' "
                                         "\\(a.ply and a.xyz\\)$"):
        io.read_folder(tmp_path)


def test_folder_with_too_few_fragments(tmp_path):
    np.save(tmp_path / "only.npy", _cloud(12))
    _write(tmp_path / "README.md", "one sherd\n")
    with pytest.raises(InputError, match=f"^{_names(tmp_path)}: holds 1 fragment file\\(s\\), at "
                                         "least 2 needed"):
        io.read_folder(tmp_path, min_fragments=2)
    assert len(io.read_folder(tmp_path)) == 1


def test_missing_folder_and_file_as_folder(tmp_path):
    with pytest.raises(InputError, match=f"^{_names(tmp_path / 'gone')}: no such folder$"):
        io.read_folder(tmp_path / "gone")
    f = _write(tmp_path / "a.xyz", "1 2 3\n")
    with pytest.raises(InputError, match=f"^{_names(f)}: is not a folder$"):
        io.read_folder(f)


def test_bad_file_in_folder_names_that_file(tmp_path):
    np.save(tmp_path / "a.npy", _cloud(12))
    f = _write(tmp_path / "b.xyz", "1 2 3\n" * 3)
    with pytest.raises(InputError, match=f"^{_names(f)}: has 3 points"):
        io.read_folder(tmp_path)


# ---------------------------------------------------------------------------- CLI


def test_cli_missing_file(tmp_path, capsys):
    f = tmp_path / "missing.ply"
    assert main(["boundary", str(f)]) == 2
    out, err = capsys.readouterr()
    assert out == ""
    assert err == f"refit3d boundary: error: {f}: no such file\n"


def test_cli_missing_file_relative(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["boundary", "missing.ply"]) == 2
    err = capsys.readouterr().err
    assert err == "refit3d boundary: error: missing.ply: no such file\n"


@pytest.mark.parametrize(("name", "data"), [("bad.ply", _GARBAGE), ("bad.stl", _GARBAGE),
                                            ("bad.xyz", "1 2 3\n"), ("bad.las", "x")])
def test_cli_bad_file(tmp_path, capsys, name, data):
    f = _write(tmp_path / name, data)
    assert main(["boundary", str(f)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"refit3d boundary: error: {f}: ")
    assert err.count("\n") == 1 and err.endswith("\n") and "Traceback" not in err


# ---------------------------------------------------------------------------- atomic output


def test_atomic_writes_leave_no_temp_files(tmp_path):
    io.write_ply(tmp_path / "a.ply", _cloud(12), colors=np.zeros((12, 3), np.uint8))
    io.write_json(tmp_path / "t.json", {"k": 1})
    io.write_json(tmp_path / "t.json", {"k": 2})  # replaces
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.ply", "t.json"]
    assert json.loads((tmp_path / "t.json").read_text()) == {"k": 2}


def test_outputs_get_umask_permissions(tmp_path):
    old = os.umask(0o022)
    try:
        io.write_json(tmp_path / "t.json", [])
        io.write_ply(tmp_path / "a.ply", _cloud(12))
    finally:
        os.umask(old)
    assert (tmp_path / "t.json").stat().st_mode & 0o777 == 0o644
    assert (tmp_path / "a.ply").stat().st_mode & 0o777 == 0o644


@pytest.mark.skipif(not Path("/proc/self/status").is_file(), reason="umask read from /proc")
@pytest.mark.parametrize(("umask", "want"), [(0o077, 0o600), (0o027, 0o640), (0o002, 0o664)])
def test_outputs_follow_other_umasks_without_changing_it(tmp_path, monkeypatch, umask, want):
    """The umask is read, never set: os.umask is process-wide, so setting it (even briefly, to
    read it) races with other threads that create files."""
    old = os.umask(umask)
    try:
        def no_umask(mask):
            raise AssertionError("os.umask called")

        monkeypatch.setattr(os, "umask", no_umask)
        io.write_json(tmp_path / "t.json", [])
        monkeypatch.undo()
    finally:
        assert os.umask(old) == umask  # unchanged
    assert (tmp_path / "t.json").stat().st_mode & 0o777 == want


def test_failed_json_write_keeps_previous_file(tmp_path, monkeypatch):
    dst = tmp_path / "t.json"
    io.write_json(dst, {"old": True})
    before = dst.read_bytes()

    def broken_dump(obj, fh, **kw):
        fh.write('{"new": ')  # a partial write, then a failure
        raise RuntimeError("disk full")

    monkeypatch.setattr(io.json, "dump", broken_dump)
    with pytest.raises(RuntimeError, match="disk full"):
        io.write_json(dst, {"new": True})
    assert dst.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["t.json"]


def test_failed_ply_write_keeps_previous_file(tmp_path, monkeypatch):
    import plyfile

    dst = tmp_path / "a.ply"
    io.write_ply(dst, _cloud(12))
    before = dst.read_bytes()

    def broken_write(self, stream):
        stream.write(b"ply\nformat binary_little_endian 1.0\n")
        raise OSError("no space left on device")

    monkeypatch.setattr(plyfile.PlyData, "write", broken_write)
    with pytest.raises(OSError, match="no space left"):
        io.write_ply(dst, _cloud(30, seed=5))
    assert dst.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["a.ply"]


def test_interrupt_inside_atomic_output(tmp_path):
    dst = tmp_path / "x.bin"
    with pytest.raises(KeyboardInterrupt), io.atomic_output(dst) as fh:
        fh.write(b"half")
        raise KeyboardInterrupt
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------------------- inputs untouched


def test_reading_never_modifies_the_input(tmp_path):
    pts = _cloud(12, seed=50)
    vx = {c: ("f8", pts[:, i]) for i, c in enumerate("xyz")}
    files = [
        _write(tmp_path / "a.ply", _ply_bytes("binary_little_endian", vx, faces=[[0, 1, 2]])),
        _write(tmp_path / "b.ply", _ply_bytes("ascii", vx)),
        _write(tmp_path / "c.xyz", "".join(f"{x!r} {y!r} {z!r}\n" for x, y, z in pts.tolist())),
        _write(tmp_path / "d.obj", "".join(f"v {x!r} {y!r} {z!r}\n" for x, y, z in pts.tolist())),
        _write(tmp_path / "e.pcd", _pcd_header(list("xyz"), [8] * 3, ["F"] * 3, [1] * 3, 12,
                                               "binary").encode() + pts.astype("<f8").tobytes()),
    ]
    np.save(tmp_path / "f.npy", pts)
    files.append(tmp_path / "f.npy")
    old = 1_600_000_000
    for f in files:
        os.utime(f, (old, old))
    before = {f: f.read_bytes() for f in files}
    frags = io.read_folder(tmp_path)
    for frag in frags:  # the returned arrays are writable copies, not views of the file
        frag.points[:] = 0.0
    del frags
    for f in files:
        assert f.read_bytes() == before[f], f
        assert f.stat().st_mtime == old, f
