"""Frames from ROS 1 ``.bag`` and ROS 2 (sqlite3, MCAP) bags, read with ``rosbags``: no ROS installation needed.

An image topic (``sensor_msgs/Image`` or ``CompressedImage``) and a point-cloud topic (``sensor_msgs/PointCloud2``)
are paired by nearest header stamp within a tolerance; every message that finds no partner is counted in
:class:`BagReport`, never dropped without a word. The intrinsics come from a ``CameraInfo`` topic or are given.

Reading is two passes over the two topics: the first reads the stamps, the second keeps the raw bytes of the
selected pairs only, which are decoded when a frame is asked for, so a long bag costs little memory.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path

import numpy as np
import torch

from kcalib.data.folder import INTENSITY_FIELDS
from kcalib.data.frame import Frame, evenly_spaced
from kcalib.geometry.camera import Camera

logger = logging.getLogger("kcalib")

IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
POINTS_TYPE = "sensor_msgs/msg/PointCloud2"
CAMERA_INFO_TYPE = "sensor_msgs/msg/CameraInfo"

# sensor_msgs/PointField datatypes
_POINT_FIELD_TYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}
# encodings of sensor_msgs/Image: (channels, dtype, channel order to take for RGB)
_ENCODINGS = {
    "rgb8": (3, "u1", [0, 1, 2]),
    "rgba8": (4, "u1", [0, 1, 2]),
    "bgr8": (3, "u1", [2, 1, 0]),
    "bgra8": (4, "u1", [2, 1, 0]),
    "8uc3": (3, "u1", [2, 1, 0]),
    "8uc4": (4, "u1", [2, 1, 0]),
    "rgb16": (3, "u2", [0, 1, 2]),
    "bgr16": (3, "u2", [2, 1, 0]),
    "mono8": (1, "u1", [0, 0, 0]),
    "8uc1": (1, "u1", [0, 0, 0]),
    "mono16": (1, "u2", [0, 0, 0]),
    "16uc1": (1, "u2", [0, 0, 0]),
}


class BagError(ValueError):
    """A bag that cannot give frames: a missing topic, no pair within the tolerance, a layout kcalib cannot read."""


@dataclass
class BagReport:
    """What reading a bag found, for the log and the output files.

    Attributes:
        images, scans: messages on the image and point-cloud topics.
        pairs: image/scan pairs within the tolerance; ``unmatched_images`` and ``unmatched_scans`` found none.
        selected: pairs kept (``max_frames`` spread over the bag).
        stamps: ``"header"`` (message header stamps) or ``"bag"`` (receive times, when headers carry none).
        median_offset_ms: median of ``scan - image`` stamp over the pairs.
        dropped_points: non-finite points (organised clouds' "no return") removed from the selected scans.
        camera_frame, lidar_frame: the ``frame_id`` of the image and point-cloud headers.
    """

    path: str
    image_topic: str
    points_topic: str
    tolerance_s: float
    images: int = 0
    scans: int = 0
    pairs: int = 0
    unmatched_images: int = 0
    unmatched_scans: int = 0
    selected: int = 0
    stamps: str = "header"
    median_offset_ms: float = 0.0
    dropped_points: int = 0
    camera_frame: str = ""
    lidar_frame: str = ""
    intrinsics_from: str = ""

    def summary(self) -> str:
        """One line for the log."""
        return (
            f"{self.path}: {self.images} images on {self.image_topic}, {self.scans} scans on {self.points_topic}; "
            f"{self.pairs} pairs within {1000 * self.tolerance_s:g} ms ({self.stamps} stamps, median offset "
            f"{self.median_offset_ms:+.1f} ms), unmatched: {self.unmatched_images} images, "
            f"{self.unmatched_scans} scans; {self.selected} frames kept; K from "
            f"{self.intrinsics_from}"
        )


def _typestore():
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.LATEST)


def _stamp_ns(message: object) -> int:
    stamp = message.header.stamp  # type: ignore[attr-defined]
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def _field(message: object, *names: str):
    for name in names:  # ROS 1 and ROS 2 spell CameraInfo's fields in different cases
        if hasattr(message, name):
            return getattr(message, name)
    raise AttributeError(names[0])


def decode_image(message: object, topic: str = "image") -> torch.Tensor:
    """Decode a ``sensor_msgs/Image`` or ``CompressedImage`` into RGB ``(3, H, W)`` float32 in ``[0, 1]``.

    Raises:
        BagError: naming ``topic``, for an encoding kcalib cannot read (Bayer, depth, float images).
    """
    data = np.asarray(message.data, dtype=np.uint8)  # type: ignore[attr-defined]
    if hasattr(message, "format"):  # CompressedImage
        import imageio.v3 as iio

        if "compressedDepth" in message.format:
            raise BagError(f"{topic}: compressedDepth images are depth, not camera images")
        try:
            array = iio.imread(BytesIO(data.tobytes()))
        except Exception as err:  # noqa: BLE001 - imageio raises many types for bad streams
            raise BagError(f"{topic}: cannot decode compressed image (format {message.format!r}): {err}") from None
        if array.ndim == 2:
            array = np.repeat(array[..., None], 3, axis=2)
        array = array[..., :3]
    else:
        encoding = message.encoding.lower()  # type: ignore[attr-defined]
        if encoding not in _ENCODINGS:
            raise BagError(
                f"{topic}: image encoding {message.encoding!r} is not supported "  # type: ignore[attr-defined]
                f"(supported: {', '.join(sorted(_ENCODINGS))}); debayer or convert it first"
            )
        channels, kind, order = _ENCODINGS[encoding]
        dtype = np.dtype(kind).newbyteorder(">" if message.is_bigendian else "<")  # type: ignore[attr-defined]
        height, width, step = int(message.height), int(message.width), int(message.step)  # type: ignore[attr-defined]
        row_bytes = width * channels * dtype.itemsize
        if step < row_bytes or data.size < step * height:
            raise BagError(
                f"{topic}: {message.encoding} image of {width}x{height} has step {step} and "  # type: ignore[attr-defined]
                f"{data.size} bytes; need a step >= {row_bytes} and {step * height} bytes"
            )
        rows = data[: step * height].reshape(height, step)[:, :row_bytes]
        array = np.ascontiguousarray(rows).view(dtype).reshape(height, width, channels)[..., order]
    scale = 65535.0 if array.dtype.itemsize == 2 else 255.0
    return torch.from_numpy(np.ascontiguousarray(array.transpose(2, 0, 1)).astype(np.float32) / scale)


def decode_points(message: object, topic: str = "points") -> tuple[torch.Tensor, int]:
    """Decode a ``sensor_msgs/PointCloud2`` into ``(N, 4)`` float32 x, y, z, intensity, fields found by name.

    Any point step, padding and row step; the intensity is the first of
    :data:`kcalib.data.folder.INTENSITY_FIELDS` present (0 when none). Points with a non-finite coordinate
    (organised clouds' "no return") are removed and counted.

    Returns:
        ``(points, dropped)``: the points and how many were removed.

    Raises:
        BagError: naming ``topic``, when x, y or z is missing or a field has an unknown datatype.
    """
    fields = {f.name: f for f in message.fields}  # type: ignore[attr-defined]
    if not {"x", "y", "z"} <= set(fields):
        raise BagError(f"{topic}: PointCloud2 has fields {sorted(fields)}; kcalib needs x, y and z")
    intensity_name = next((n for n in INTENSITY_FIELDS if n in fields), None)
    wanted = ["x", "y", "z"] + ([intensity_name] if intensity_name else [])
    order = ">" if message.is_bigendian else "<"  # type: ignore[attr-defined]
    formats = []
    for name in wanted:
        if fields[name].datatype not in _POINT_FIELD_TYPES:
            raise BagError(f"{topic}: field {name!r} has unknown PointField datatype {fields[name].datatype}")
        formats.append(order + _POINT_FIELD_TYPES[fields[name].datatype])
    point_step, width, height = int(message.point_step), int(message.width), int(message.height)  # type: ignore[attr-defined]
    row_step = int(message.row_step) or width * point_step  # type: ignore[attr-defined]
    dtype = np.dtype(
        {
            "names": wanted,
            "formats": formats,
            "offsets": [int(fields[n].offset) for n in wanted],
            "itemsize": point_step,
        }
    )
    data = np.asarray(message.data, dtype=np.uint8)  # type: ignore[attr-defined]
    if point_step * width > row_step or data.size < row_step * height or dtype.itemsize > point_step:
        raise BagError(
            f"{topic}: PointCloud2 of {width}x{height} points, point step {point_step}, row step "
            f"{row_step} does not fit its {data.size} bytes"
        )
    rows = data[: row_step * height].reshape(height, row_step)[:, : width * point_step]
    table = np.ascontiguousarray(rows).reshape(-1).view(dtype)
    columns = [table[n].astype(np.float32) for n in wanted]
    if intensity_name is None:
        columns.append(np.zeros(len(table), dtype=np.float32))
    points = np.stack(columns, axis=1)
    finite = np.isfinite(points).all(axis=1)
    return torch.from_numpy(np.ascontiguousarray(points[finite])), int((~finite).sum())


def _closest_gap_ns(image_stamps: np.ndarray, scan_stamps: np.ndarray) -> int:
    """Smallest ``|scan - image|`` stamp difference, by binary search (no ``N x M`` table for long bags)."""
    images = np.sort(image_stamps)
    right = np.clip(np.searchsorted(images, scan_stamps), 0, len(images) - 1)
    left = np.clip(right - 1, 0, len(images) - 1)
    return int(np.minimum(np.abs(images[right] - scan_stamps), np.abs(images[left] - scan_stamps)).min())


def _pair(image_stamps: np.ndarray, scan_stamps: np.ndarray, tolerance_ns: int) -> list[tuple[int, int]]:
    """Pair each scan with its nearest image within the tolerance, each image used once (closest pairs first)."""
    if len(image_stamps) == 0 or len(scan_stamps) == 0:
        return []
    order = np.argsort(image_stamps, kind="stable")
    sorted_images = image_stamps[order]
    candidates = []
    for scan, stamp in enumerate(scan_stamps):
        at = int(np.searchsorted(sorted_images, stamp))
        for j in (at - 1, at):
            if 0 <= j < len(sorted_images) and abs(int(sorted_images[j]) - int(stamp)) <= tolerance_ns:
                candidates.append((abs(int(sorted_images[j]) - int(stamp)), scan, int(order[j])))
    used_scans: set[int] = set()
    used_images: set[int] = set()
    pairs = []
    for _, scan, image in sorted(candidates):
        if scan not in used_scans and image not in used_images:
            used_scans.add(scan)
            used_images.add(image)
            pairs.append((image, scan))
    return sorted(pairs, key=lambda p: int(scan_stamps[p[1]]))


@dataclass
class _Pair:
    image_index: int
    scan_index: int
    stamp_ns: int
    raw: dict[str, tuple[object, str]] = field(default_factory=dict)


class BagFrames(Sequence[Frame]):
    """Image/scan pairs of a ROS 1 or ROS 2 bag as :class:`~kcalib.data.Frame` objects.

    Args:
        path: a ROS 1 ``.bag`` file or a ROS 2 bag folder (sqlite3 or MCAP).
        image_topic: ``sensor_msgs/Image`` or ``CompressedImage`` topic.
        points_topic: ``sensor_msgs/PointCloud2`` topic.
        T_cam_lidar: ``(4, 4)`` extrinsic every frame carries (the initial guess, or the calibration to check).
        K: ``(3, 3)`` camera matrix or a :class:`~kcalib.geometry.Camera` (with distortion); ``None`` takes the
            camera (``K``, ``D``, distortion model) from ``camera_info_topic``.
        camera_info_topic: ``sensor_msgs/CameraInfo`` topic; ``None`` with no ``K`` looks for the one beside
            ``image_topic`` (``/cam/image_raw`` -> ``/cam/camera_info``).
        tolerance_s: largest image/scan stamp difference of a pair (default 20 ms).
        max_frames: keep at most this many pairs, spread evenly over the bag.
        progress: show a progress bar while reading.

    Raises:
        BagError: one line naming the topic and the problem (missing, wrong type, no pair within the tolerance,
            unknown point layout or image encoding, a distortion model kcalib does not know).

    Example:
        >>> frames = BagFrames("run.bag", "/camera/image_raw", "/lidar/points", T_cam_lidar=T)  # doctest: +SKIP
        >>> print(frames.report.summary())  # doctest: +SKIP
    """

    def __init__(
        self,
        path: str | Path,
        image_topic: str,
        points_topic: str,
        T_cam_lidar: torch.Tensor,
        K: torch.Tensor | Camera | None = None,
        camera_info_topic: str | None = None,
        tolerance_s: float = 0.02,
        max_frames: int | None = None,
        progress: bool = True,
    ) -> None:
        from rosbags.highlevel import AnyReader

        self.path = Path(path)
        if not self.path.exists():
            raise FileNotFoundError(f"bag not found: {self.path}")
        if tolerance_s < 0:
            raise ValueError(f"tolerance_s must be >= 0, got {tolerance_s}")
        if max_frames is not None and max_frames < 1:
            raise ValueError(f"max_frames must be >= 1, got {max_frames}")
        self.T_cam_lidar = torch.as_tensor(T_cam_lidar, dtype=torch.float32)
        self.report = BagReport(str(self.path), image_topic, points_topic, tolerance_s)
        with AnyReader([self.path], default_typestore=_typestore()) as reader:
            topics = {c.topic: c.msgtype for c in reader.connections}
            self._check_topic(topics, image_topic, IMAGE_TYPES, "image")
            self._check_topic(topics, points_topic, (POINTS_TYPE,), "points")
            if K is None:
                camera_info_topic = camera_info_topic or self._camera_info_beside(topics, image_topic)
            if camera_info_topic is not None:
                self._check_topic(topics, camera_info_topic, (CAMERA_INFO_TYPE,), "camera info")
            wanted = {image_topic, points_topic} | ({camera_info_topic} if camera_info_topic else set())
            connections = [c for c in reader.connections if c.topic in wanted]
            stamps: dict[str, list[int]] = {image_topic: [], points_topic: []}
            bag_times: dict[str, list[int]] = {image_topic: [], points_topic: []}
            camera_info = None
            for connection, bag_time, raw in self._messages(reader, connections, progress, "reading stamps"):
                if connection.topic == camera_info_topic:
                    if camera_info is None:  # the first is enough: a camera's intrinsics do not change in a bag
                        camera_info = reader.deserialize(raw, connection.msgtype)
                    continue
                message = reader.deserialize(raw, connection.msgtype)
                stamps[connection.topic].append(_stamp_ns(message))
                bag_times[connection.topic].append(bag_time)
                if connection.topic == image_topic:
                    self.report.camera_frame = self.report.camera_frame or message.header.frame_id
                else:
                    self.report.lidar_frame = self.report.lidar_frame or message.header.frame_id
            self.camera = self._camera(K, camera_info, camera_info_topic)
            self.K = self.camera.K
            self.report.images, self.report.scans = len(stamps[image_topic]), len(stamps[points_topic])
            for topic, kind in ((image_topic, "image"), (points_topic, "points")):
                if not stamps[topic]:
                    raise BagError(f"{self.path}: {kind} topic {topic} has no messages")
            if all(s == 0 for s in stamps[image_topic]) or all(s == 0 for s in stamps[points_topic]):
                stamps, self.report.stamps = bag_times, "bag"
            image_stamps, scan_stamps = np.asarray(stamps[image_topic]), np.asarray(stamps[points_topic])
            pairs = _pair(image_stamps, scan_stamps, round(tolerance_s * 1e9))
            self.report.pairs = len(pairs)
            self.report.unmatched_images = self.report.images - len(pairs)
            self.report.unmatched_scans = self.report.scans - len(pairs)
            if not pairs:
                gap = _closest_gap_ns(image_stamps, scan_stamps) / 1e6
                raise BagError(
                    f"{self.path}: no scan on {points_topic} has an image on {image_topic} within "
                    f"{1000 * tolerance_s:g} ms (closest: {gap:.1f} ms); raise the tolerance"
                )
            self.report.median_offset_ms = float(np.median([scan_stamps[s] - image_stamps[i] for i, s in pairs])) / 1e6
            pairs = [pairs[i] for i in evenly_spaced(len(pairs), max_frames)]
            self._pairs = [_Pair(i, s, int(scan_stamps[s])) for i, s in pairs]
            self.report.selected = len(self._pairs)
            self._keep_raw(reader, [c for c in connections if c.topic != camera_info_topic], progress)
        self._counted: set[int] = set()
        logger.info("%s", self.report.summary())

    def _check_topic(self, topics: dict[str, str], topic: str, types: tuple[str, ...], kind: str) -> None:
        if topic not in topics:
            listing = ", ".join(f"{t} ({m.split('/')[-1]})" for t, m in sorted(topics.items()))
            raise BagError(f"{self.path}: {kind} topic {topic} is not in the bag (topics: {listing})")
        if topics[topic] not in types:
            raise BagError(f"{self.path}: {kind} topic {topic} holds {topics[topic]}, expected {' or '.join(types)}")

    def _camera_info_beside(self, topics: dict[str, str], image_topic: str) -> str | None:
        namespace = image_topic.rsplit("/", 1)[0]
        found = [t for t, m in topics.items() if m == CAMERA_INFO_TYPE and t.rsplit("/", 1)[0] == namespace]
        return found[0] if len(found) == 1 else None

    def _camera(self, K: torch.Tensor | Camera | None, camera_info: object, topic: str | None) -> Camera:
        if K is not None:
            self.report.intrinsics_from = "the given K"
            return K if isinstance(K, Camera) else Camera(torch.as_tensor(K, dtype=torch.float32))
        if topic is None:
            raise BagError(
                f"{self.path}: no K given and no CameraInfo topic beside the image topic; name the "
                "camera info topic or give a calibration file with K"
            )
        if camera_info is None:
            raise BagError(f"{self.path}: camera info topic {topic} has no messages")
        distortion = torch.from_numpy(np.asarray(_field(camera_info, "d", "D"), dtype=np.float32))
        K = torch.from_numpy(np.asarray(_field(camera_info, "k", "K"), dtype=np.float32).reshape(3, 3))
        model = _field(camera_info, "distortion_model") or "plumb_bob"
        try:
            camera = Camera(K, distortion if distortion.numel() else None, model)
        except ValueError as err:
            raise BagError(f"{self.path}: camera info topic {topic}: {err}") from None
        self.report.intrinsics_from = topic + (f" ({camera.model} distortion)" if camera.is_distorted else "")
        return camera

    @staticmethod
    def _messages(reader, connections, progress: bool, what: str):
        from tqdm import tqdm

        total = sum(c.msgcount for c in connections)
        yield from tqdm(
            reader.messages(connections=connections),
            total=total,
            desc=what,
            unit="msg",
            disable=not progress,
            leave=False,
        )

    def _keep_raw(self, reader, connections, progress: bool) -> None:
        wanted = {("image", p.image_index): p for p in self._pairs} | {("points", p.scan_index): p for p in self._pairs}
        image_topic = self.report.image_topic
        counts = {"image": 0, "points": 0}
        for connection, _, raw in self._messages(reader, connections, progress, "reading frames"):
            kind = "image" if connection.topic == image_topic else "points"
            pair = wanted.get((kind, counts[kind]))
            counts[kind] += 1
            if pair is not None:
                pair.raw[kind] = (bytes(raw), connection.msgtype)
        self._is_ros1 = not reader.is2
        self._typestore = reader.typestore  # the bag's own definitions (ROS 1 headers carry a seq field)

    def _deserialize(self, raw: bytes, msgtype: str) -> object:
        if self._is_ros1:
            return self._typestore.deserialize_ros1(raw, msgtype)
        return self._typestore.deserialize_cdr(raw, msgtype)

    def __len__(self) -> int:
        return len(self._pairs)

    def __getitem__(self, index: int) -> Frame:  # type: ignore[override]
        if not -len(self) <= index < len(self):
            raise IndexError(f"frame {index} out of range for {len(self)} frames")
        pair = self._pairs[index]
        image = decode_image(self._deserialize(*pair.raw["image"]), self.report.image_topic)
        points, dropped = decode_points(self._deserialize(*pair.raw["points"]), self.report.points_topic)
        if dropped and index % len(self) not in self._counted:
            self._counted.add(index % len(self))
            self.report.dropped_points += dropped
        name = f"{pair.stamp_ns // 1_000_000_000}.{pair.stamp_ns % 1_000_000_000:09d}"
        return Frame(
            image, points, self.K.clone(), self.T_cam_lidar.clone(), name, self.camera.distortion, self.camera.model
        )


def open_bag(
    path: str | Path,
    image_topic: str,
    points_topic: str,
    calib: str | Path | None = None,
    init: str | Path | None = None,
    camera_info_topic: str | None = None,
    tolerance_s: float = 0.02,
    max_frames: int | None = None,
    progress: bool = True,
) -> BagFrames:
    """Open a bag with its calibration taken the way the command line does.

    ``K`` comes from ``camera_info_topic`` when it is named, else from ``calib`` when that holds ``K``, else from the
    ``CameraInfo`` topic beside the image topic. The extrinsic the frames carry is ``init`` when given, else the one
    in ``calib``.

    Args:
        path, image_topic, points_topic, camera_info_topic, tolerance_s, max_frames, progress: as
            :class:`BagFrames`.
        calib: a calibration file (any format of :mod:`kcalib.data.calibration_io`) with ``K`` and/or the extrinsic.
        init: a calibration file whose extrinsic the frames carry instead of ``calib``'s.

    Raises:
        BagError: as :class:`BagFrames`, and when neither ``init`` nor ``calib`` gives an extrinsic.
    """
    from kcalib.data.calibration_io import read_calibration_file, read_extrinsic

    calibration = read_calibration_file(calib) if calib is not None else None
    if init is not None:
        T = read_extrinsic(init)
    elif calibration is not None and calibration.T_cam_lidar is not None:
        T = calibration.T_cam_lidar
    else:
        raise BagError(f"{path}: no extrinsic to start from; give an initial extrinsic or a calibration file with one")
    K = None
    if camera_info_topic is None and calibration is not None and calibration.K is not None:
        try:
            K = Camera(calibration.K, calibration.distortion, calibration.distortion_model or "radtan")
        except ValueError as err:
            raise BagError(f"{calibration.path}: {err}") from None
    return BagFrames(
        path,
        image_topic,
        points_topic,
        T,
        K=K,
        camera_info_topic=camera_info_topic,
        tolerance_s=tolerance_s,
        max_frames=max_frames,
        progress=progress,
    )


def write_bag(
    path: str | Path,
    frames: Sequence[Frame],
    image_topic: str = "/camera/image_raw",
    points_topic: str = "/lidar/points",
    camera_info_topic: str | None = "/camera/camera_info",
    version: str = "ros2",
    compressed: bool = False,
    period_s: float = 0.1,
    offset_s: float = 0.003,
    camera_frame: str = "camera",
    lidar_frame: str = "lidar",
) -> Path:
    """Write frames as a bag, e.g. to hand a reproducible case to someone (the tests and benchmarks use it).

    Images go out as ``rgb8`` ``Image`` (or PNG ``CompressedImage``), scans as ``PointCloud2`` with float32 x, y, z,
    intensity, the camera (``K``, the lens' coefficients and model) as ``CameraInfo``. Frame ``i`` is stamped
    ``i * period_s``, its scan ``offset_s`` later.

    Args:
        path: ``.bag`` file (``version="ros1"``) or a new ROS 2 bag folder (``"ros2"`` sqlite3, ``"mcap"``).
        frames: the frames (their ``K`` goes into the camera info).
        image_topic, points_topic, camera_info_topic: topic names (``camera_info_topic=None`` writes none).
        compressed: write PNG ``CompressedImage`` instead of raw ``Image``.

    Raises:
        FileExistsError: when ``path`` exists (never overwritten).
    """
    from rosbags.rosbag1 import Writer as Writer1
    from rosbags.rosbag2 import StoragePlugin
    from rosbags.rosbag2 import Writer as Writer2
    from rosbags.typesys import Stores, get_typestore

    path = Path(path)
    if path.exists():
        raise FileExistsError(f"{path} exists; not overwritten")
    if version not in ("ros1", "ros2", "mcap"):
        raise ValueError(f"version must be 'ros1', 'ros2' or 'mcap', got {version!r}")
    typestore = get_typestore(Stores.ROS1_NOETIC if version == "ros1" else Stores.ROS2_HUMBLE)
    types = typestore.types
    names = ("Image", "CompressedImage", "PointCloud2", "PointField", "CameraInfo", "RegionOfInterest")
    msg = {name: types[f"sensor_msgs/msg/{name}"] for name in names}
    Header, Time = types["std_msgs/msg/Header"], types["builtin_interfaces/msg/Time"]

    def header(t_ns: int, frame_id: str):
        stamp = Time(sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000)
        return (
            Header(seq=0, stamp=stamp, frame_id=frame_id)
            if version == "ros1"
            else Header(stamp=stamp, frame_id=frame_id)
        )

    def serialize(message, msgtype: str):
        return (
            typestore.serialize_ros1(message, msgtype)
            if version == "ros1"
            else typestore.serialize_cdr(message, msgtype)
        )

    image_type = "sensor_msgs/msg/CompressedImage" if compressed else "sensor_msgs/msg/Image"
    if version == "ros1":
        writer = Writer1(path)
    else:
        plugin = StoragePlugin.MCAP if version == "mcap" else StoragePlugin.SQLITE3
        writer = Writer2(path, version=9, storage_plugin=plugin)
    with writer:
        image_conn = writer.add_connection(image_topic, image_type, typestore=typestore)
        points_conn = writer.add_connection(points_topic, POINTS_TYPE, typestore=typestore)
        info_conn = (
            writer.add_connection(camera_info_topic, CAMERA_INFO_TYPE, typestore=typestore)
            if camera_info_topic
            else None
        )
        fields = [
            msg["PointField"](name=n, offset=4 * i, datatype=7, count=1)
            for i, n in enumerate("x y z intensity".split())
        ]
        for i, frame in enumerate(frames):
            t_image = round(i * period_s * 1e9) + 1_000_000_000
            t_scan = t_image + round(offset_s * 1e9)
            pixels = np.ascontiguousarray((frame.image.clamp(0, 1) * 255).round().byte().permute(1, 2, 0).numpy())
            height, width = pixels.shape[:2]
            if compressed:
                import imageio.v3 as iio

                data = np.frombuffer(iio.imwrite("<bytes>", pixels, extension=".png"), dtype=np.uint8)
                image = msg["CompressedImage"](header=header(t_image, camera_frame), format="png", data=data)
            else:
                image = msg["Image"](
                    header=header(t_image, camera_frame),
                    height=height,
                    width=width,
                    encoding="rgb8",
                    is_bigendian=0,
                    step=3 * width,
                    data=pixels.reshape(-1),
                )
            writer.write(image_conn, t_image, serialize(image, image_type))
            pts = np.ascontiguousarray(frame.points.numpy(), dtype=np.float32)
            cloud = msg["PointCloud2"](
                header=header(t_scan, lidar_frame),
                height=1,
                width=len(pts),
                fields=fields,
                is_bigendian=False,
                point_step=16,
                row_step=16 * len(pts),
                data=pts.view(np.uint8).reshape(-1),
                is_dense=True,
            )
            writer.write(points_conn, t_scan, serialize(cloud, POINTS_TYPE))
            if info_conn is not None:
                K = frame.K.double().numpy()
                P = np.concatenate([K, np.zeros((3, 1))], axis=1).reshape(-1)
                roi = msg["RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
                names = ("D", "K", "R", "P") if version == "ros1" else ("d", "k", "r", "p")
                lens = frame.camera
                D = np.zeros(5) if lens.distortion is None else lens.distortion.double().numpy()
                model = "plumb_bob" if len(D) <= 5 else "rational_polynomial"
                model = "equidistant" if lens.model == "fisheye" else model
                values = (D, K.reshape(-1), np.eye(3).reshape(-1), P)
                info = msg["CameraInfo"](
                    header=header(t_image, camera_frame),
                    height=height,
                    width=width,
                    distortion_model=model,
                    binning_x=0,
                    binning_y=0,
                    roi=roi,
                    **dict(zip(names, values, strict=True)),
                )
                writer.write(info_conn, t_image, serialize(info, CAMERA_INFO_TYPE))
    return path


__all__ = ["BagError", "BagFrames", "BagReport", "decode_image", "decode_points", "open_bag", "write_bag"]
