"""Frames and folders the data tests build (shared by test_folder, test_dataset and test_resize)."""

import numpy as np
import torch
from skimage import io

from kcalib.data import (
    Frame,
)
from tests.conftest import kitti_T, scan_points


def synthetic_frames(n=3, size=(60, 200)):
    K = torch.tensor([[100.0, 0.0, 99.5], [0.0, 100.0, 29.5], [0.0, 0.0, 1.0]])
    frames = []
    for i in range(n):
        g = torch.Generator().manual_seed(i)
        pts = torch.cat([scan_points(2000 + 100 * i, 1, g)[0], torch.rand(2000 + 100 * i, 1, generator=g)], 1)
        frames.append(Frame(torch.rand(3, *size, generator=g), pts, K, kitti_T(), name=f"synthetic/{i}"))
    return frames


def write_folder(root, frame, fmt):
    (root / "images").mkdir(parents=True)
    (root / "points").mkdir()
    io.imsave(
        root / "images" / "a.png", (frame.image.permute(1, 2, 0).numpy() * 255).astype(np.uint8), check_contrast=False
    )
    pts = frame.points.numpy()
    if fmt == "npy":
        np.save(root / "points" / "a.npy", pts)
    elif fmt == "bin":
        pts.tofile(root / "points" / "a.bin")
    else:
        header = "# .PCD v0.7\nVERSION 0.7\nFIELDS x y z intensity\nSIZE 4 4 4 4\nTYPE F F F F\nCOUNT 1 1 1 1\n"
        header += f"WIDTH {len(pts)}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {len(pts)}\nDATA {fmt}\n"
        body = (
            pts.astype(np.float32).tobytes()
            if fmt == "binary"
            else "\n".join(" ".join(f"{v:.9g}" for v in p) for p in pts)
        )
        (root / "points" / "a.pcd").write_bytes(header.encode() + (body if isinstance(body, bytes) else body.encode()))


def write_compressed_pcd(path, columns):
    """Write a PCD the way PCL does by default: DATA binary_compressed, LZF over the fields one after another."""
    import lzf

    names = list(columns)
    types = {np.dtype(np.float32): ("F", 4), np.dtype(np.uint16): ("U", 2), np.dtype(np.float64): ("F", 8)}
    n = len(columns[names[0]])
    header = (
        "\n".join(
            [
                "VERSION 0.7",
                "FIELDS " + " ".join(names),
                "SIZE " + " ".join(str(types[columns[k].dtype][1]) for k in names),
                "TYPE " + " ".join(types[columns[k].dtype][0] for k in names),
                "COUNT " + " ".join("1" for _ in names),
                f"WIDTH {n}",
                "HEIGHT 1",
                "VIEWPOINT 0 0 0 1 0 0 0",
                f"POINTS {n}",
                "DATA binary_compressed",
            ]
        )
        + "\n"
    )
    body = b"".join(np.ascontiguousarray(columns[k]).tobytes() for k in names)
    packed = lzf.compress(body, 2 * len(body) + 16)  # random floats do not shrink: allow growth
    path.write_bytes(header.encode() + np.array([len(packed), len(body)], "<u4").tobytes() + packed)
