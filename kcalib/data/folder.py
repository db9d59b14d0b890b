"""A generic folder of images and scans with one calibration file (RELLIS-3D style and users' own rigs)."""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

from kcalib.data.calibration_io import read_calibration_file, read_camera_and_extrinsic, read_extrinsic
from kcalib.data.frame import Frame, FrameSelection, evenly_spaced
from kcalib.data.kitti import (
    KittiObjectFrames,
    KittiRawFrames,
    check_principal_point,
    find_kitti_raw_drive,
    read_image,
    read_velodyne_bin,
)
from kcalib.data.nuscenes import NuScenesFrames, NuScenesKeyframe, find_nuscenes_tables, read_nuscenes_bin

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
SCAN_SUFFIXES = (".bin", ".npy", ".pcd", ".ply")
# Names a LiDAR driver gives its return strength, in the order taken when a cloud has several.
INTENSITY_FIELDS = ("intensity", "reflectance", "reflectivity", "i")

_PCD_TYPES = {
    ("F", 4): np.float32,
    ("F", 8): np.float64,
    ("U", 1): np.uint8,
    ("U", 2): np.uint16,
    ("U", 4): np.uint32,
    ("I", 1): np.int8,
    ("I", 2): np.int16,
    ("I", 4): np.int32,
}


def _decompress_pcd(path, raw, offset, fields, types, sizes, counts, n) -> dict[str, np.ndarray]:
    """Columns of a ``DATA binary_compressed`` body: two uint32 sizes, then LZF of the fields one after another."""
    import lzf

    if len(raw) - offset < 8:
        raise ValueError(f"{path}: binary_compressed PCD body is truncated (no size header)")
    packed, unpacked = np.frombuffer(raw, dtype="<u4", count=2, offset=offset)
    body = raw[offset + 8 : offset + 8 + int(packed)]
    if len(body) < packed:
        raise ValueError(f"{path}: binary_compressed PCD body holds {len(body)} bytes, its header says {packed}")
    data = lzf.decompress(body, int(unpacked)) if unpacked else b""
    if data is None or len(data) != unpacked:
        raise ValueError(f"{path}: binary_compressed PCD body does not decompress to {unpacked} bytes")
    columns, start = {}, 0
    for name, t, size, count in zip(fields, types, sizes, counts, strict=True):
        length = n * size * count
        if start + length > len(data):
            raise ValueError(f"{path}: binary_compressed PCD holds {len(data)} bytes, {n} points need more")
        values = np.frombuffer(data, dtype=_PCD_TYPES[(t, size)], count=n * count, offset=start)
        columns[name] = values.reshape(n, count)[:, 0].astype(np.float64)
        start += length
    return columns


def read_pcd(path: str | Path) -> torch.Tensor:
    """Read a PCD file (``DATA ascii``, ``binary`` or ``binary_compressed``) as ``(N, 4)`` float32 x, y, z, intensity.

    The intensity is the first of :data:`INTENSITY_FIELDS` present, else 0. ``binary_compressed``
    (PCL's default) is LZF-compressed field by field. Points with NaN coordinates
    (PCD's marker for "no return" in organised clouds) are dropped with a warning that gives their count; any
    other non-finite value is an error.

    Raises:
        ValueError: naming the file, for missing x/y/z fields or a truncated or corrupt body.
    """
    path = Path(path)
    raw = path.read_bytes()
    header: dict[str, list[str]] = {}
    offset = 0
    while True:
        end = raw.find(b"\n", offset)
        if end < 0:
            raise ValueError(f"{path}: PCD header has no DATA line")
        line = raw[offset:end].decode("ascii", errors="replace").strip()
        offset = end + 1
        if not line or line.startswith("#"):
            continue
        key, *values = line.split()
        header[key.upper()] = values
        if key.upper() == "DATA":
            break
    fields = header.get("FIELDS", [])
    if not {"x", "y", "z"} <= set(fields):
        raise ValueError(f"{path}: PCD needs x, y, z fields, got {fields}")
    sizes = [int(s) for s in header["SIZE"]]
    types = header["TYPE"]
    counts = [int(c) for c in header.get("COUNT", ["1"] * len(fields))]
    n = int(header["POINTS"][0]) if "POINTS" in header else int(header["WIDTH"][0]) * int(header["HEIGHT"][0])
    mode = header["DATA"][0].lower()
    if mode == "ascii":
        table = np.loadtxt(raw[offset:].decode("ascii").splitlines(), dtype=np.float64, ndmin=2)
        columns = {}
        col = 0
        for name, count in zip(fields, counts, strict=True):
            columns[name] = table[:, col]
            col += count
    elif mode == "binary":
        dtype = np.dtype(
            [
                (f"{name}_{i}" if count > 1 else name, _PCD_TYPES[(t, s)])
                for name, t, s, count in zip(fields, types, sizes, counts, strict=True)
                for i in range(count)
            ]
        )
        if len(raw) - offset < n * dtype.itemsize:
            raise ValueError(f"{path}: PCD body holds {len(raw) - offset} bytes, {n} points need {n * dtype.itemsize}")
        table = np.frombuffer(raw, dtype=dtype, count=n, offset=offset)
        columns = {name: table[name].astype(np.float64) for name in fields if name in table.dtype.names}
    elif mode == "binary_compressed":
        columns = _decompress_pcd(path, raw, offset, fields, types, sizes, counts, n)
    else:
        raise ValueError(f"{path}: PCD DATA {mode!r} is not supported (use ascii, binary or binary_compressed)")
    intensity = next((columns[k] for k in INTENSITY_FIELDS if k in columns), np.zeros(len(columns["x"])))
    pts = _without_no_returns(np.stack([columns["x"], columns["y"], columns["z"], intensity], axis=1), path)
    return torch.from_numpy(np.ascontiguousarray(pts))


_PLY_TYPES = {
    "char": "i1",
    "int8": "i1",
    "uchar": "u1",
    "uint8": "u1",
    "short": "i2",
    "int16": "i2",
    "ushort": "u2",
    "uint16": "u2",
    "int": "i4",
    "int32": "i4",
    "uint": "u4",
    "uint32": "u4",
    "float": "f4",
    "float32": "f4",
    "double": "f8",
    "float64": "f8",
}


def read_ply(path: str | Path) -> torch.Tensor:
    """Read the vertices of a PLY file (``ascii``, ``binary_little_endian`` or ``binary_big_endian``) as ``(N, 4)``.

    Columns are x, y, z and the first of :data:`INTENSITY_FIELDS` found by name, else 0.
    Only the vertex element is read; it must come first, as point-cloud writers put it.

    Points with NaN coordinates are dropped with a warning that counts them (see :func:`read_scan`).

    Raises:
        ValueError: naming the file, for a missing header, x/y/z, list properties in the vertices, a short body, or
            non-finite values other than NaN coordinates.
    """
    path = Path(path)
    raw = path.read_bytes()
    end = raw.find(b"end_header")
    if not raw.startswith(b"ply") or end < 0:
        raise ValueError(f"{path}: not a PLY file (no 'ply' ... 'end_header' header)")
    body = raw.index(b"\n", end) + 1
    fmt, count, props, element = None, 0, [], None
    for line in raw[:end].decode("ascii", errors="replace").splitlines():
        words = line.split()
        if not words:
            continue
        if words[0] == "format":
            fmt = words[1]
        elif words[0] == "element":
            element = words[1]
            if element == "vertex":
                count = int(words[2])
            elif not props:
                raise ValueError(f"{path}: PLY element {element!r} comes before the vertices")
        elif words[0] == "property" and element == "vertex":
            if words[1] == "list":
                raise ValueError(f"{path}: PLY vertex property {words[-1]!r} is a list; expected scalars")
            if words[1] not in _PLY_TYPES:
                raise ValueError(f"{path}: PLY property type {words[1]!r} is unknown")
            props.append((words[2], _PLY_TYPES[words[1]]))
    names = [n for n, _ in props]
    if not {"x", "y", "z"} <= set(names):
        raise ValueError(f"{path}: PLY vertices need x, y, z properties, got {names}")
    if fmt == "ascii":
        table = np.loadtxt(raw[body:].decode("ascii").splitlines()[:count], dtype=np.float64, ndmin=2)
        columns = {n: table[:, i] for i, n in enumerate(names)}
    elif fmt in ("binary_little_endian", "binary_big_endian"):
        order = "<" if fmt == "binary_little_endian" else ">"
        dtype = np.dtype([(n, order + t) for n, t in props])
        if len(raw) - body < count * dtype.itemsize:
            raise ValueError(f"{path}: PLY body holds {len(raw) - body} bytes, {count} vertices need more")
        table = np.frombuffer(raw, dtype=dtype, count=count, offset=body)
        columns = {n: table[n].astype(np.float64) for n in names}
    else:
        raise ValueError(f"{path}: PLY format {fmt!r} is not supported")
    intensity = next((columns[k] for k in INTENSITY_FIELDS if k in columns), np.zeros(count))
    pts = _without_no_returns(np.stack([columns["x"], columns["y"], columns["z"], intensity], axis=1), path)
    return torch.from_numpy(np.ascontiguousarray(pts))


def _without_no_returns(pts: np.ndarray, path: str | Path) -> np.ndarray:
    """Drop the points with NaN coordinates (the "no return" of organised clouds), with a warning that counts them.

    ``pts``: ``(N, 4)`` x, y, z, intensity. Returns float32 ``(M, 4)``. Any other non-finite value (an infinite
    coordinate, a NaN or infinite intensity) is no marker a driver writes: a ``ValueError`` gives the count.
    """
    pts = np.asarray(pts, dtype=np.float32)
    no_return = np.isnan(pts[:, :3]).any(axis=1)
    if no_return.any():
        warnings.warn(
            f"{path}: dropped {int(no_return.sum())} of {len(pts)} points with NaN coordinates (no return)",
            stacklevel=3,
        )
        pts = pts[~no_return]
    bad = int((~np.isfinite(pts)).any(axis=1).sum())
    if bad:
        raise ValueError(f"{path}: {bad} of {len(pts)} points hold an infinite coordinate or a non-finite intensity")
    return pts


def read_scan(path: str | Path) -> torch.Tensor:
    """Read a LiDAR scan as ``(N, 4)`` float32 x, y, z, intensity.

    Formats: ``.bin`` (KITTI, 4 float32; ``.pcd.bin``: nuScenes, 5 float32), ``.npy`` ``(N, 3|4)``, ``.pcd``, ``.ply``.
    In ``.npy``, ``.pcd`` and ``.ply`` scans, points with NaN coordinates (an organised cloud's "no return") are dropped
    with a warning that counts them; any other non-finite value is an error, as is any in a ``.bin`` scan (a format
    with no such marker).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"scan not found: {path}")
    suffix = path.suffix.lower()
    if path.name.lower().endswith(".pcd.bin"):
        return read_nuscenes_bin(path)
    if suffix == ".bin":
        return read_velodyne_bin(path)
    if suffix == ".pcd":
        return read_pcd(path)
    if suffix == ".ply":
        return read_ply(path)
    if suffix == ".npy":
        array = np.load(path)
        if array.ndim != 2 or array.shape[1] not in (3, 4):
            raise ValueError(f"{path}: expected an (N, 3) or (N, 4) array, got shape {array.shape}")
        if array.shape[1] == 3:
            array = np.concatenate([array, np.zeros((len(array), 1), array.dtype)], axis=1)
        return torch.from_numpy(np.ascontiguousarray(_without_no_returns(array, path)))
    raise ValueError(f"{path}: unsupported scan format {suffix!r} (expected one of {SCAN_SUFFIXES})")


def pair_by_stem(image_dir: str | Path, scan_dir: str | Path) -> list[tuple[Path, Path]]:
    """Pair the images and scans of two folders by file stem (``000001.png`` with ``000001.bin``), sorted.

    Raises:
        ValueError: naming the files without a partner (nothing is dropped silently), or when there is no pair.

    Example:
        >>> import tempfile
        >>> root = Path(tempfile.mkdtemp())
        >>> for name in ("b.png", "a.png", "a.bin", "b.pcd"):
        ...     _ = (root / name).write_bytes(b"")
        >>> [(i.name, s.name) for i, s in pair_by_stem(root, root)]
        [('a.png', 'a.bin'), ('b.png', 'b.pcd')]
    """
    image_dir, scan_dir = Path(image_dir), Path(scan_dir)
    for folder in (image_dir, scan_dir):
        if not folder.is_dir():
            raise FileNotFoundError(f"folder not found: {folder}")
    images = {p.stem: p for p in sorted(image_dir.iterdir()) if p.suffix.lower() in IMAGE_SUFFIXES}
    scans = {p.stem: p for p in sorted(scan_dir.iterdir()) if p.suffix.lower() in SCAN_SUFFIXES}
    unpaired = sorted(set(images) ^ set(scans))
    if unpaired:
        raise ValueError(f"{image_dir}, {scan_dir}: {len(unpaired)} files have no partner image/scan: {unpaired[:10]}")
    if not images:
        raise ValueError(f"{image_dir}, {scan_dir}: no image/scan pairs found")
    return [(images[stem], scans[stem]) for stem in sorted(images)]


class FolderFrames(Sequence[Frame]):
    """Image/scan pairs matched by file stem, sharing one calibration.

    Args:
        root: folder holding the calibration file (``calib.yaml``, ``calib.yml`` or ``calib.json`` unless ``calib``
            is given) and the data, either in ``images/`` and ``points/`` subfolders or side by side in ``root``.
        calib: path of the calibration file (any format of :mod:`kcalib.data.calibration_io`).

    Frames whose image has no scan (or the reverse) are not silently dropped: the constructor raises, listing them.
    """

    def __init__(self, root: str | Path, calib: str | Path | None = None) -> None:
        self.root = Path(root)
        if not self.root.is_dir():
            raise FileNotFoundError(f"folder not found: {self.root}")
        if calib is None:
            candidates = [self.root / name for name in ("calib.yaml", "calib.yml", "calib.json")]
            found = [c for c in candidates if c.is_file()]
            if not found:
                raise FileNotFoundError(f"{self.root}: no calib.yaml / calib.yml / calib.json; pass calib=")
            calib = found[0]
        self.camera, self.T_cam_lidar = read_camera_and_extrinsic(calib)
        self.K = self.camera.K
        image_dir = self.root / "images" if (self.root / "images").is_dir() else self.root
        points_dir = self.root / "points" if (self.root / "points").is_dir() else self.root
        pairs = pair_by_stem(image_dir, points_dir)
        self.images = {image.stem: image for image, _ in pairs}
        self.scans = {image.stem: scan for image, scan in pairs}
        self.ids = sorted(self.images)

    def __len__(self) -> int:
        return len(self.ids)

    def __getitem__(self, index: int) -> Frame:  # type: ignore[override]
        stem = self.ids[index]
        image = read_image(self.images[stem])
        check_principal_point(self.K, image, str(self.images[stem]))
        points = read_scan(self.scans[stem])
        return Frame(
            image, points, self.K.clone(), self.T_cam_lidar.clone(), stem, self.camera.distortion, self.camera.model
        )


def open_frames(
    root: str | Path, ids: Sequence[str] | None = None, max_frames: int | None = None, deskew: bool = False
) -> Sequence[Frame]:
    """Open a data folder as frames, whichever layout it has.

    A KITTI object split (``velodyne/``), a KITTI raw drive (``velodyne_points/data``, or a recording day holding
    one drive), a nuScenes keyframe (``calibration.json``, one frame per camera), a nuScenes release as downloaded
    (a ``v1.0-*`` tables folder, one frame per keyframe and camera: :class:`~kcalib.data.nuscenes.NuScenesFrames`),
    else a :class:`FolderFrames` folder.

    Args:
        root: the folder.
        ids: KITTI frame ids or nuScenes camera names (``CAM_FRONT``, ...) to keep, and for a nuScenes release also
            scene names (``scene-0061``, ...); ``None`` keeps all.
        max_frames: keep at most this many of them, spread evenly from the first to the last (a drive's frames
            follow each other at 10 Hz, so neighbours see nearly the same scene); ``None`` keeps all.
        deskew: a KITTI raw drive's scans are brought to the instant of their image with its OXTS records
            (:class:`KittiRawFrames`); any other layout is an error.

    Example:
        >>> frames = open_frames("2011_09_26/2011_09_26_drive_0005_sync", max_frames=20)  # doctest: +SKIP
        >>> len(frames)  # doctest: +SKIP
        20
    """
    if max_frames is not None and max_frames < 1:
        raise ValueError(f"max_frames must be >= 1, got {max_frames}")
    source = _open_layout(Path(root), ids, deskew)
    return source if max_frames is None else FrameSelection(source, evenly_spaced(len(source), max_frames))


def _open_layout(root: Path, ids: Sequence[str] | None, deskew: bool) -> Sequence[Frame]:
    if not root.exists():
        raise FileNotFoundError(f"data folder not found: {root}")
    drive = None if (root / "velodyne").is_dir() else find_kitti_raw_drive(root)
    if drive is not None:
        return KittiRawFrames(*drive, ids=ids, deskew=deskew)
    if deskew:
        already = (
            " (a nuScenes release's sweeps are motion-compensated already, and each is brought to its image's instant)"
            if find_nuscenes_tables(root) is not None
            else ""
        )
        raise ValueError(
            f"{root}: deskewing needs a KITTI raw drive (velodyne_points/data and oxts/data); this is not one{already}"
        )
    if (root / "velodyne").is_dir():
        return KittiObjectFrames(root, ids=ids)
    if (root / "calibration.json").is_file() and not any(root.glob("calib.*")):
        return NuScenesKeyframe(root, cameras=ids)
    if find_nuscenes_tables(root) is not None:
        scenes = [i for i in ids or [] if i.startswith("scene-")]
        cameras = [i for i in ids or [] if not i.startswith("scene-")]
        return NuScenesFrames(root, cameras=cameras or None, scenes=scenes or None)
    if ids:
        raise ValueError(
            f"{root}: frame ids select KITTI frames or nuScenes cameras, but this is not a KITTI split "
            "(no velodyne/), a KITTI raw drive (no velodyne_points/data), a nuScenes keyframe (no "
            "calibration.json) nor a nuScenes release (no v1.0-* tables)"
        )
    return FolderFrames(root)


def calibration_for(calib: str | Path, stem: str) -> Path:
    """Return the calibration of frame ``stem``: ``calib`` itself, or the file of that name in a ``calib/`` folder."""
    calib = Path(calib)
    if not calib.is_dir():
        return calib
    for suffix in (".txt", ".json", ".yaml", ".yml"):
        if (calib / f"{stem}{suffix}").is_file():
            return calib / f"{stem}{suffix}"
    raise FileNotFoundError(f"{calib}: no calibration named {stem}.txt, .json or .yaml for frame {stem}")


def open_image_scan_pairs(
    image: str | Path, points: str | Path, calib: str | Path, init: str | Path | None = None
) -> tuple[list[Frame], str]:
    """Open an image and a scan, or two folders of them paired by name, as frames of one rig.

    Args:
        image, points: files, or folders paired with :func:`pair_by_stem`.
        calib: one calibration file for all frames, or a ``calib/`` folder with one per frame (matched by name).
        init: a file whose extrinsic every frame carries instead of the calibration's (which then need hold ``K``
            alone, with its lens).

    Returns:
        ``(frames, camera_frame)``: the frames, each with its camera (lens included) and the start extrinsic, and
        the name of the camera frame the extrinsic maps into.

    Raises:
        ValueError: when the frames' calibration files hold different extrinsics (not one rig), or ``image`` and
            ``points`` are not both files or both folders.
    """
    image, points = Path(image), Path(points)
    if image.is_dir() != points.is_dir():
        raise ValueError(f"{image} and {points} must both be files or both be folders")
    pairs = pair_by_stem(image, points) if image.is_dir() else [(image, points)]
    calibrations = [read_calibration_file(calibration_for(calib, image_file.stem)) for image_file, _ in pairs]
    cameras = [c.camera() for c in calibrations]
    if init is not None:  # the calibration files need no extrinsic then
        T_start = read_extrinsic(init)
    else:
        first = calibrations[0]
        for c in calibrations:
            if c.T_cam_lidar is None:
                raise ValueError(
                    f"{c.path}: no extrinsic to start from (T_cam_lidar); give one there, or an initial extrinsic (a "
                    "CAD value, the previous calibration)"
                )
            if not torch.allclose(c.T_cam_lidar, first.T_cam_lidar, atol=1e-4):
                raise ValueError(
                    f"{c.path} and {first.path} hold different extrinsics: these frames are not one rig "
                    "(calibrate them apart, or give one initial extrinsic)"
                )
        T_start = first.T_cam_lidar
    frames = [
        Frame(read_image(i), read_scan(p), camera.K, T_start, i.stem, camera.distortion, camera.model)
        for (i, p), camera in zip(pairs, cameras, strict=True)
    ]
    return frames, calibrations[0].camera_frame
