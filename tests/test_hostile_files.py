"""Hostile files users may be handed: foreign checkpoints that try to write files or hang
``zoo import``, and images whose header promises more pixels than any reader should decode.

Every hostile file is generated here, byte by byte where the point is what a writer would never
produce (raw pickle opcodes, a FIFO tar member, a PNG of 20000 x 20000 zero rows).
"""
import json
import os
import pickle
import pickletools
import struct
import subprocess
import sys
import tarfile
import textwrap
import zlib
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from zoo.errors import DataError
from zoo.interop.foreign import ForeignPickleError, read_foreign

ROOT = Path(__file__).resolve().parent.parent


def _zoo(args, cwd, env=None, timeout=240):
    """``python -m zoo ARGS`` in a fresh process (a hostile file must not touch this one)."""
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1", **(env or {})}
    return subprocess.run([sys.executable, "-m", "zoo", *map(str, args)], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=timeout)


# -- pickles of the legacy (non-zip, non-tar) torch format, written opcode by opcode ----------------------------
def _text(s: str) -> bytes:
    b = s.encode()
    return pickle.BINUNICODE + struct.pack("<I", len(b)) + b


def _legacy_file(path: Path, body: bytes) -> Path:
    """A file in torch's legacy layout: magic number, protocol, system info, ``body``, storage keys."""
    head = b"".join(pickle.dumps(x, protocol=2) for x in
                    (0x1950A86A20F9469CFC6C, 1001, {"protocol_version": 1001, "little_endian": True,
                                                    "type_sizes": {"short": 2, "int": 4, "long": 4}}))
    with open(os.devnull, "w") as null:
        pickletools.dis(body, out=null)                       # a well-formed pickle, opcode by opcode
    path.write_bytes(head + body + pickle.dumps([], protocol=2))
    return path


def _module_pid(ref: bytes) -> bytes:
    """``('module', <ref>, 'grconvnet.py', <source>)`` as a persistent id: torch's legacy loader
    compares <source> with the class's and, when ``dump_patches`` is set, writes ``__name__.patch``."""
    return (pickle.MARK + _text("module") + ref + _text("grconvnet.py") + _text("print('planted')\n")
            + pickle.TUPLE + pickle.BINPERSID)


def _planting_pickle(target: Path) -> bytes:
    """BUILD ``dump_patches=True`` and ``__name__=<target>`` onto torch's own ``_rebuild_tensor``
    (an admitted global), then hand it to the legacy loader as a ``module`` persistent id."""
    return (pickle.PROTO + b"\x02"
            + pickle.GLOBAL + b"torch._utils\n_rebuild_tensor\n" + pickle.BINPUT + b"\x00"
            + pickle.NONE + pickle.EMPTY_DICT + pickle.MARK
            + _text("dump_patches") + pickle.NEWTRUE + _text("__name__") + _text(str(target))
            + pickle.SETITEMS + pickle.TUPLE2 + pickle.BUILD + pickle.POP
            + _module_pid(pickle.BINGET + b"\x00") + pickle.STOP)


def test_build_onto_an_admitted_global_is_refused_and_writes_nothing(tmp_path):
    target = tmp_path / "planted"
    src = _legacy_file(tmp_path / "patch.pt", _planting_pickle(target))
    out = tmp_path / "x.ckpt"
    res = _zoo(["import", src, f"out={out}"], cwd=tmp_path)
    assert res.returncode == 2, res.stdout[-2000:] + res.stderr[-2000:]
    err = res.stderr.strip().splitlines()
    assert len(err) == 1 and "BUILD" in err[0] and "torch._utils._rebuild_tensor" in err[0] \
        and str(src) in err[0], err
    assert not Path(f"{target}.patch").exists() and not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["patch.pt"]


def test_module_persistent_id_of_a_non_network_is_refused(tmp_path):
    body = pickle.PROTO + b"\x02" + _module_pid(pickle.GLOBAL + b"torch._utils\n_rebuild_tensor\n") + pickle.STOP
    src = _legacy_file(tmp_path / "pid.pt", body)
    with pytest.raises(ForeignPickleError, match=r"pid\.pt: refusing the persistent id \('module', "
                                                 r"torch\._utils\._rebuild_tensor"):
        read_foreign(src)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pid.pt"]


def test_build_on_a_state_dict_keeps_only_torch_metadata(tmp_path):
    """A state dict's OrderedDict carries ``_metadata`` (a BUILD torch writes); any other
    attribute BUILT onto it is refused."""
    sd = torch.nn.Conv2d(1, 2, 3).state_dict()
    torch.save(sd, tmp_path / "sd.pt", _use_new_zipfile_serialization=False)
    assert set(read_foreign(tmp_path / "sd.pt").tensors) == {"weight", "bias"}
    body = (pickle.PROTO + b"\x02" + pickle.GLOBAL + b"collections\nOrderedDict\n" + pickle.EMPTY_TUPLE
            + pickle.REDUCE + pickle.EMPTY_DICT + _text("keys") + _text("planted") + pickle.SETITEM
            + pickle.BUILD + pickle.STOP)
    with pytest.raises(ForeignPickleError, match=r"refusing BUILD of \['keys'\] on a collections\.OrderedDict"):
        read_foreign(_legacy_file(tmp_path / "od.pt", body))


# -- legacy tar checkpoints ----------------------------------------------------------------------------------------
def _tar(path: Path, members: list[tarfile.TarInfo]) -> Path:
    with tarfile.open(path, "w", format=tarfile.PAX_FORMAT) as tar:
        info = tarfile.TarInfo("sys_info")
        data = pickle.dumps({"protocol_version": 1001}, protocol=2)
        info.size = len(data)
        import io

        tar.addfile(info, io.BytesIO(data))
        for m in members:
            tar.addfile(m)
    return path


def test_fifo_storages_member_is_refused_not_waited_on(tmp_path):
    fifo = tarfile.TarInfo("storages")
    fifo.type = tarfile.FIFOTYPE
    src = _tar(tmp_path / "fifo.tar", [fifo])
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    try:
        res = _zoo(["import", src, f"out={tmp_path / 'x.ckpt'}"], cwd=tmp_path, env={"TMPDIR": str(tmp)}, timeout=180)
    except subprocess.TimeoutExpired:
        pytest.fail(f"zoo import still waiting on the FIFO member after 180 s; left in TMPDIR: {os.listdir(tmp)}")
    assert res.returncode == 2, res.stderr[-2000:]
    err = res.stderr.strip().splitlines()
    assert len(err) == 1 and "fifo.tar" in err[0] and "'storages'" in err[0] and "FIFO" in err[0], err
    # torch's loader extracts into a tempfile.mkdtemp() folder (tmpXXXX); importing torch may leave its own caches
    assert [p.name for p in tmp.iterdir() if p.name.startswith("tmp")] == [] and not (tmp_path / "x.ckpt").exists()


def _link(name, target, kind):
    m = tarfile.TarInfo(name)
    m.type, m.linkname = kind, target
    return m


def _regular(name):
    return tarfile.TarInfo(name)          # size 0


@pytest.mark.parametrize("member, what", [
    (_link("storages", "/etc/passwd", tarfile.SYMTYPE), r"'storages' is a symbolic link"),
    (_link("storages", "sys_info", tarfile.LNKTYPE), r"'storages' is a hard link"),
    (_link("storages", "", tarfile.CHRTYPE), r"'storages' is a character device"),
    (_regular("/tmp/storages"), r"'/tmp/storages' is an absolute path"),
    (_regular("../storages"), r"'\.\./storages' leaves the archive"),
], ids=["symlink", "hardlink", "device", "absolute", "dotdot"])
def test_tar_members_other_than_plain_files_are_refused(tmp_path, monkeypatch, member, what):
    import tempfile

    tmp = tmp_path / "tmp"
    tmp.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(tmp))
    src = _tar(tmp_path / "bad.tar", [member])
    with pytest.raises(DataError, match=rf"bad\.tar: legacy tar member {what}"):
        read_foreign(src)
    assert list(tmp.iterdir()) == []
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.tar", "tmp"]


# -- images whose header asks for too many pixels ------------------------------------------------------------------
def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


def huge_png(path: Path, width: int, height: int, bit_depth: int = 16, colour: int = 0) -> Path:
    """A valid PNG of zero rows, small on disk: IHDR and one IDAT streamed through a compressobj."""
    channels = {0: 1, 2: 3}[colour]
    row = bytes(1 + width * channels * bit_depth // 8)          # filter byte 0 + zero samples
    block = row * max(1, (4 << 20) // len(row))
    rows_per_block = len(block) // len(row)
    comp = zlib.compressobj(1)                                 # fast; 800 MB of zeros -> 3.4 MB
    parts, done = [], 0
    while done < height:
        n = min(rows_per_block, height - done)
        parts.append(comp.compress(block if n == rows_per_block else row * n))
        done += n
    parts.append(comp.flush())
    ihdr = struct.pack(">IIBBBBB", width, height, bit_depth, colour, 0, 0, 0)
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + _chunk(b"IHDR", ihdr) + _chunk(b"IDAT", b"".join(parts))
                     + _chunk(b"IEND", b""))
    return path


def test_huge_png_is_refused_from_its_header_with_little_memory(tmp_path):
    src = huge_png(tmp_path / "huge.png", 20000, 20000)
    assert src.stat().st_size < 4 << 20
    # a fresh process allowed 3 GiB more address space after its imports: decoding would need 0.8 GB for the pixels alone
    # and several GB after the conversions; refusing from the header stays near the import footprint
    code = textwrap.dedent(f"""
        import json, resource, sys
        from datamodules.images import read_depth_image, read_rgb_image
        from zoo.interop.camera import CameraInfo, read_frame
        vm = next(int(line.split()[1]) for line in open("/proc/self/status") if line.startswith("VmSize:"))
        resource.setrlimit(resource.RLIMIT_AS, ((vm << 10) + (3 << 30), resource.RLIM_INFINITY))
        base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        out = {{}}
        for name, call in (("depth", lambda: read_depth_image({str(src)!r})),
                           ("rgb", lambda: read_rgb_image({str(src)!r})),
                           ("frame", lambda: read_frame({str(src)!r}, CameraInfo(600, 600, 320, 240)))):
            try:
                call()
                out[name] = "read"
            except Exception as exc:
                out[name] = type(exc).__name__ + ": " + str(exc)
        out["grew_kb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - base
        print(json.dumps(out))
    """)
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=240)
    assert res.returncode == 0, res.stderr[-3000:]
    out = json.loads(res.stdout.strip().splitlines()[-1])
    for name in ("depth", "rgb", "frame"):
        msg = out[name]
        assert msg.startswith("DataError: ") and len(msg.splitlines()) == 1, msg
        assert str(src) in msg and "20000x20000" in msg and "400 megapixels" in msg and "limit of 100 megapixels" in msg
    assert out["grew_kb"] < 100_000, out


def _tiff_header(width: int, height: int, big_endian: bool = False) -> bytes:
    """The first IFD of a TIFF naming only its size (enough for the header check)."""
    e = ">" if big_endian else "<"
    entries = [(256, 4, 1, width), (257, 4, 1, height)]
    ifd = struct.pack(e + "H", len(entries)) + b"".join(struct.pack(e + "HHII", *x) for x in entries) + bytes(4)
    return (b"MM\x00*" if big_endian else b"II*\x00") + struct.pack(e + "I", 8) + ifd


def _jpeg_header(width: int, height: int) -> bytes:
    app0 = b"\xff\xe0" + struct.pack(">H", 16) + b"JFIF\x00\x01\x01\x00\x00\x01\x00\x01\x00\x00"
    sof = b"\xff\xc0" + struct.pack(">HBHHB", 11, 8, height, width, 1) + b"\x01\x11\x00"
    return b"\xff\xd8" + app0 + sof + b"\xff\xd9"


@pytest.mark.parametrize("name, data", [
    ("big.tiff", _tiff_header(12000, 9000)),
    ("big_mm.tif", _tiff_header(12000, 9000, big_endian=True)),
    ("big.jpg", _jpeg_header(12000, 9000)),
    ("big.bmp", b"BM" + bytes(12) + struct.pack("<Iii", 40, 12000, -9000) + bytes(28)),
    ("big.pgm", b"P5\n# a comment\n12000 9000\n65535\n"),
], ids=["tiff", "tiff-big-endian", "jpeg", "bmp", "pgm"])
def test_other_formats_are_sized_from_their_headers(tmp_path, name, data):
    from datamodules.images import image_size, read_depth_image, read_rgb_image

    (tmp_path / name).write_bytes(data)
    assert image_size(tmp_path / name) == (12000, 9000)
    reader = read_depth_image if name.endswith((".tiff", ".tif")) else read_rgb_image
    with pytest.raises(DataError, match=rf"{name}: 12000x9000 pixels \(108 megapixels\) is over the limit of 100"):
        reader(tmp_path / name)


def test_real_files_are_sized_like_opencv_reads_them(tmp_path):
    from datamodules.images import image_size, read_depth_image

    d = np.full((37, 53), 700, np.uint16)
    for suffix in (".png", ".tiff", ".jpg", ".bmp", ".webp", ".pgm"):
        img = d if suffix in (".png", ".tiff", ".pgm") else np.zeros((37, 53, 3), np.uint8)
        assert cv2.imwrite(str(tmp_path / f"a{suffix}"), img)
        assert image_size(tmp_path / f"a{suffix}") == (53, 37), suffix
    assert cv2.imwrite(str(tmp_path / "f.tiff"), d.astype(np.float32) / 1000)
    assert image_size(tmp_path / "f.tiff") == (53, 37)
    np.save(tmp_path / "a.npy", d.astype(np.float32) / 1000)
    assert read_depth_image(tmp_path / "a.npy").shape == (37, 53)
    with pytest.raises(DataError, match=r"a\.npy: 53x37 pixels \(0\.001961 megapixels\) is over the limit of "
                                        r"0\.001 megapixels"):
        read_depth_image(tmp_path / "a.npy", max_pixels=1000)
    (tmp_path / "what.png").write_bytes(b"GIF89a" + bytes(20))
    with pytest.raises(DataError, match=r"what\.png: not a PNG, JPEG, TIFF, BMP, WebP, EXR or PNM image"):
        read_depth_image(tmp_path / "what.png")


@pytest.fixture(scope="module")
def ckpt(grasping_ggcnn):
    return grasping_ggcnn[0]


def test_predict_refuses_an_image_over_max_megapixels(tmp_path, ckpt, capsys):
    from zoo.cli import main

    big = huge_png(tmp_path / "big.png", 1500, 1000)          # 1.5 megapixels, 3 MB of 16-bit zeros
    capsys.readouterr()
    assert main(["predict", f"ckpt={ckpt}", f"input={big}", "max_megapixels=1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "big.png: 1500x1000 pixels (1.5 megapixels) is over the limit of 1 megapixels" in err[0]
    assert main(["predict", f"ckpt={ckpt}", f"input={big}", "max_megapixels=0"]) == 2
    assert "max_megapixels: must be a number > 0" in capsys.readouterr().err


def test_predict_stream_skips_and_counts_an_image_over_the_limit(tmp_path, ckpt, capsys):
    from zoo.cli import main

    images = tmp_path / "images"
    images.mkdir()
    huge_png(images / "big.png", 1500, 1000)
    d = np.full((96, 108), 700, np.uint16)
    d[30:60, 40:56] = 640
    cv2.imwrite(str(images / "ok.png"), d)
    capsys.readouterr()
    assert main(["predict", f"ckpt={ckpt}", f"input={images}", "progress=false", "max_megapixels=1"]) == 0
    captured = capsys.readouterr()
    summary = json.loads(captured.out)
    assert summary["written"] == 1 and summary["skipped"] == 1
    assert summary["skipped_files"][0]["file"] == str(images / "big.png")
    assert "1500x1000 pixels" in summary["skipped_files"][0]["reason"] and "big.png" in captured.err
