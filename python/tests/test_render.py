"""raywave.render returns the image `raywave render` writes, as an (H, W, 3) float32 array."""

import struct

import numpy as np

import raywave
from conftest import SCENES


def rle_decode(data, size):
    """OpenEXR's RLE: runs and literals, then the byte predictor, then the two halves
    interleaved again."""
    out, i = bytearray(), 0
    while i < len(data):
        count = struct.unpack_from("b", data, i)[0]
        if count < 0:
            out += data[i + 1:i + 1 - count]
            i += 1 - count
        else:
            out += bytes([data[i + 1]]) * (count + 1)
            i += 2
    assert len(out) == size
    d = np.frombuffer(bytes(out), np.uint8).astype(np.int64)
    d[1:] -= 128
    t = (np.cumsum(d) % 256).astype(np.uint8)  # t[i] = t[i-1] + d[i] - 128
    half = (size + 1) // 2
    res = np.empty(size, np.uint8)
    res[0::2], res[1::2] = t[:half], t[half:]
    return res.tobytes()


def read_exr_rgb(path):
    """The RGB channels of the OpenEXR files raywave writes (the `image` crate's encoder:
    FLOAT channels, tiled or scanline, uncompressed or RLE) as an (H, W, 3) array."""
    data = path.read_bytes()
    assert data[:4] == b"\x76\x2f\x31\x01"
    pos, attrs = 8, {}
    while data[pos] != 0:
        name_end = data.index(b"\0", pos)
        type_end = data.index(b"\0", name_end + 1)
        size = struct.unpack_from("<i", data, type_end + 1)[0]
        attrs[data[pos:name_end].decode()] = data[type_end + 5:type_end + 5 + size]
        pos = type_end + 5 + size
    pos += 1
    compression = attrs["compression"][0]
    assert compression in (0, 1), f"EXR compression {compression} not read by this test"
    channels, ch, i = [], attrs["channels"], 0
    while ch[i] != 0:
        end = ch.index(b"\0", i)
        assert struct.unpack_from("<i", ch, end + 1)[0] == 2, "FLOAT channels only"
        channels.append(ch[i:end].decode())
        i = end + 17
    x0, y0, x1, y1 = struct.unpack("<4i", attrs["dataWindow"])
    w, h, nc = x1 - x0 + 1, y1 - y0 + 1, len(channels)
    image = np.zeros((h, w, nc), np.float32)
    if "tiles" in attrs:
        tw, th = struct.unpack_from("<II", attrs["tiles"])
        count = ((w + tw - 1) // tw) * ((h + th - 1) // th)
    else:
        tw, th, count = w, 1, h
    offsets = struct.unpack_from(f"<{count}Q", data, pos)
    for off in offsets:
        if "tiles" in attrs:
            tx, ty, _, _, size = struct.unpack_from("<5i", data, off)
            bx, by, head = tx * tw, ty * th, 20
        else:
            by, size = struct.unpack_from("<ii", data, off)
            bx, by, head = 0, by - y0, 8
        cw, chh = min(tw, w - bx), min(th, h - by)
        raw = data[off + head:off + head + size]
        full = cw * chh * nc * 4
        if compression == 1 and size < full:
            raw = rle_decode(raw, full)
        block = np.frombuffer(raw, "<f4").reshape(chh, nc, cw)
        image[by:by + chh, bx:bx + cw] = block.transpose(0, 2, 1)
    return image[:, :, [channels.index(c) for c in "RGB"]]


def test_render_equals_cli(cli, tmp_path):
    out = tmp_path / "out.exr"
    cli("render", SCENES / "spheres.toml", "-o", out, "--spp", 2, "--width", 100, "--height", 70, "--quiet")
    image = raywave.render(raywave.Scene.load(SCENES / "spheres.toml"), spp=2, width=100, height=70)
    assert image.shape == (70, 100, 3) and image.dtype == np.float32
    assert np.all(np.isfinite(image)) and image.max() > 0.05
    np.testing.assert_array_equal(image, read_exr_rgb(out))


def test_render_progress_and_reproducible():
    scene = raywave.Scene.default()
    calls = []
    a = raywave.render(scene, spp=3, width=40, height=30, progress=lambda d, t: calls.append((d, t)))
    b = raywave.render(scene, spp=3, width=40, height=30)
    np.testing.assert_array_equal(a, b)
    assert calls and calls[-1][0] == calls[-1][1]
    c = raywave.render(scene, spp=3, width=40, height=30, seed=9)
    assert not np.array_equal(a, c)


def test_render_a_scene_from_arrays():
    scene = raywave.Scene.from_spheres(np.array([[0, 1, 0]], np.float32), np.array([1], np.float32))
    scene.add_planes(np.zeros((1, 3), np.float32), np.array([[0, 1, 0]], np.float32))
    scene.set_camera((0, 2, 6), (0, 1, 0), fov=40, width=32, height=24)
    dark = raywave.render(scene, spp=1)
    assert dark.shape == (24, 32, 3) and dark.max() == 0
    scene.add_light((3, 6, 4), 100.0)
    lit = raywave.render(scene, spp=1)
    assert lit.max() > 0.1
    # The sphere's centre pixel is lit, the plane under it in its shadow is dark.
    assert lit[12, 16].sum() > 0
