"""A procedural street-scene simulator: a camera image and an HDL-64E-like scan of the same ray-cast scene.

The scene (LiDAR frame: x forward, y left, z up, LiDAR at the origin) is a road with lane markings between raised
sidewalks, building facades with windows, doors, bay windows and balconies along both sides, rows of parked cars and
traffic ahead (a body box and a cabin box), pedestrians, bollards, bushes, poles with signs and trees (a trunk and a
spherical crown). The near furniture matters: it is where a translation error moves depth pixels the most, and
with it a 12.5 cm lateral error changes about as many depth pixels as in real KITTI frames
(``examples/scene_sensitivity.py``). The
camera image and the LiDAR scan are cast against the same primitives, so image edges fall where the depth jumps,
as in real data. Textures come from scikit-image's bundled images (brick, grass, gravel) and procedural patterns;
shading is Lambertian with an ambient term. Every scene varies its layout and its rig: LiDAR height, camera lever
arm, a few degrees of mount rotation and the focal length, so that a network cannot memorise one ``T_cam_lidar``.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from skimage import data as skdata

from kcalib.data.frame import Frame
from kcalib.geometry import invert_transform, vec_to_transform
from kcalib.geometry.camera import Camera

SPLIT_SEED_OFFSETS = {"train": 0, "validation": 1_000_000, "test": 2_000_000}
"""Simulated scene seeds per split: a split's scenes never overlap another's (training seeds stay below 1,000,000)."""


def split_seed(split: str, seed: int = 0) -> int:
    """Seed of the first simulated scene of ``split`` (``"train"``, ``"validation"`` or ``"test"``).

    Example:
        >>> split_seed("test", 3)
        2000003
    """
    if split not in SPLIT_SEED_OFFSETS:
        raise ValueError(f"split must be one of {sorted(SPLIT_SEED_OFFSETS)}, got {split!r}")
    return SPLIT_SEED_OFFSETS[split] + seed


_NOMINAL_CAM_FROM_LIDAR = torch.tensor(
    [[0.0, -1.0, 0.0, 0.0], [0.0, 0.0, -1.0, -0.08], [1.0, 0.0, 0.0, -0.27], [0.0, 0.0, 0.0, 1.0]], dtype=torch.float64
)


@dataclass
class SimulatorConfig:
    """Settings of :class:`SyntheticFrames` (defaults: KITTI camera 2 and a Velodyne HDL-64E).

    ``distortion`` and ``camera_model`` give the camera a lens (:class:`kcalib.geometry.Camera`): the image is then
    rendered through it, pixel by pixel, and the frames carry the coefficients.
    """

    image_size: tuple[int, int] = (375, 1242)
    focal: float = 721.5
    beams: int = 64
    elevation_deg: tuple[float, float] = (2.0, -24.8)
    azimuth_step_deg: float = 0.17
    max_range: float = 100.0
    range_noise_m: float = 0.02
    dropout: float = 0.05
    lidar_height: tuple[float, float] = (1.6, 1.9)
    lever_arm_m: float = 0.1
    mount_rot_deg: float = 3.0
    focal_jitter: float = 0.05
    distortion: tuple[float, ...] | None = None
    camera_model: str = "radtan"

    @classmethod
    def kitti_like(cls, image_size: tuple[int, int]) -> SimulatorConfig:
        """KITTI camera 2's field of view at another image size (focal 721.5 px scaled by ``W / 1242``)."""
        return cls(image_size=tuple(image_size), focal=721.5 * image_size[1] / 1242.0)


@functools.cache
def _texture(name: str) -> torch.Tensor:
    """Return a scikit-image texture as float32 in ``[0, 1]``, read once a process (reading took ~15 ms a frame)."""
    return torch.from_numpy(getattr(skdata, name)().astype(np.float32) / 255.0)


POLE, TRUNK, CROWN, SIGN = 4, 5, 6, 7  # materials (boxes: 1 facade, 2 sidewalk, 3 car, 7 sign)


class _Scene:
    """Axis-aligned boxes, vertical cylinders and spheres over a ground plane, with per-primitive materials."""

    def __init__(self, rng: np.random.Generator, height: float, device: torch.device) -> None:
        self.ground_z = -height
        half_road = rng.uniform(3.5, 6.0)
        sidewalk = rng.uniform(2.0, 4.0)
        self.half_road, self.curb = half_road, 0.15
        boxes, colors = [], []  # (xmin, ymin, zmin, xmax, ymax, zmax), material id
        for side in (-1.0, 1.0):
            x = -30.0
            while x < 90.0:  # facades of varied depth and height
                length = rng.uniform(8.0, 25.0)
                inner = half_road + sidewalk + rng.uniform(0.0, 3.0)
                y0, y1 = sorted((side * inner, side * (inner + 10.0)))
                boxes.append((x, y0, self.ground_z, x + length, y1, self.ground_z + rng.uniform(6.0, 20.0)))
                colors.append(1)
                x += length + rng.uniform(0.0, 4.0)
            y0, y1 = sorted((side * half_road, side * (half_road + sidewalk + 3.0)))
            boxes.append((-30.0, y0, self.ground_z, 90.0, y1, self.ground_z + self.curb))  # sidewalk
            colors.append(2)
        # Street furniture close to the camera, where a translation error moves image points the most; without it
        # a lateral error changed about half as many depth pixels as in real KITTI frames
        # (examples/scene_sensitivity.py).
        for side in (-1.0, 1.0):  # rows of parked cars by the curb, with gaps
            x = rng.uniform(-4.0, 8.0)
            while x < 55.0 and rng.random() < 0.85:
                length, width = rng.uniform(3.8, 4.8), rng.uniform(1.6, 1.9)
                if rng.random() < 0.8:
                    self._add_car(boxes, colors, x, side * (half_road - rng.uniform(1.0, 1.4)), length, width)
                x += length + rng.uniform(0.5, 6.0)
        for _ in range(rng.integers(0, 4)):  # traffic ahead
            y = rng.uniform(-half_road + 1.2, half_road - 1.2)
            self._add_car(boxes, colors, rng.uniform(5.0, 30.0), y, rng.uniform(3.8, 4.8), rng.uniform(1.6, 1.9))
        for _ in range(rng.integers(0, 6)):  # pedestrians and cyclists on the sidewalks
            x, y = rng.uniform(2.0, 30.0), rng.choice([-1.0, 1.0]) * (half_road + rng.uniform(0.3, sidewalk))
            w, tall = rng.uniform(0.25, 0.4), rng.uniform(1.5, 1.9)
            boxes.append((x - w, y - w, self.ground_z, x + w, y + w, self.ground_z + tall))
            colors.append(3)
        for side in (-1.0, 1.0):  # bay windows, balconies and porches sticking out of the facades
            for facade in [b for b, c in zip(boxes, colors, strict=True) if c == 1 and (b[1] > 0) == (side > 0)]:
                for _ in range(rng.integers(0, 3)):
                    inner = facade[1] if side > 0 else facade[4]
                    x = rng.uniform(facade[0], max(facade[0], facade[3] - 2.0))
                    z0 = self.ground_z + rng.uniform(0.0, max(0.0, facade[5] - self.ground_z - 3.0))
                    depth = rng.uniform(0.3, 1.2)
                    y0, y1 = sorted((inner, inner - side * depth))
                    boxes.append((x, y0, z0, x + rng.uniform(1.5, 4.0), y1, z0 + rng.uniform(1.0, 3.0)))
                    colors.append(1)
        self.boxes = boxes
        self.box_material = torch.tensor(colors, device=device)
        self.box_tint = torch.from_numpy(rng.uniform(0.3, 1.0, size=(len(boxes), 3))).float().to(device)
        # Vertical cylinders (x, y, radius, top z, material): poles by the kerb and tree trunks on the sidewalk.
        self.cylinders = [
            (
                rng.uniform(2.0, 60.0),
                rng.choice([-1.0, 1.0]) * (half_road + 0.5),
                rng.uniform(0.08, 0.15),
                self.ground_z + 7.0,
                POLE,
            )
            for _ in range(rng.integers(2, 7))
        ]
        for side in (-1.0, 1.0):  # bollards along the kerb
            if rng.random() < 0.4:
                x0, step = rng.uniform(0.0, 20.0), rng.uniform(1.5, 3.0)
                for k in range(int(rng.integers(3, 12))):
                    self.cylinders.append((x0 + k * step, side * (half_road + 0.3), 0.07, self.ground_z + 0.9, POLE))
        self.spheres = []  # (x, y, z, radius): tree crowns and bushes
        for _ in range(rng.integers(0, 8)):
            x, side, radius = rng.uniform(1.0, 40.0), rng.choice([-1.0, 1.0]), rng.uniform(0.4, 1.0)
            y = side * (half_road + sidewalk + rng.uniform(-0.5, 0.5))
            self.spheres.append((x, y, self.ground_z + 0.6 * radius, radius))
        for _ in range(rng.integers(2, 8)):
            x, side = rng.uniform(3.0, 70.0), rng.choice([-1.0, 1.0])
            y, trunk = side * (half_road + rng.uniform(0.8, sidewalk)), rng.uniform(2.0, 3.5)
            crown = rng.uniform(1.2, 2.5)
            self.cylinders.append((x, y, rng.uniform(0.12, 0.25), self.ground_z + trunk + crown * 0.5, TRUNK))
            self.spheres.append((x, y, self.ground_z + trunk + crown * 0.7, crown))
        # Signs on about half of the poles: thin boxes facing the road, red or white (drawn last so that adding them
        # left the rest of each scene unchanged).
        for x, y, _, top, kind in list(self.cylinders):
            if kind == POLE and rng.random() < 0.5:
                self.boxes.append((x - 0.03, y - 0.35, top - 1.2, x + 0.03, y + 0.35, top - 0.5))
                colour = (0.8, 0.1, 0.1) if rng.random() < 0.5 else (0.9, 0.9, 0.9)
                self.box_material = torch.cat([self.box_material, torch.tensor([SIGN], device=device)])
                self.box_tint = torch.cat([self.box_tint, torch.tensor([colour], device=device)])
        self.textures = {name: _texture(name).to(device) for name in ("brick", "grass", "gravel")}
        self.sun = torch.tensor([0.4, 0.3, 0.85], device=device)
        self.sun = self.sun / self.sun.norm()
        self.device = device

    def _add_car(self, boxes: list, colors: list, x: float, y: float, length: float, width: float) -> None:
        """Add a car: a body box and a cabin box, rear at ``x``, centred on ``y``."""
        z = self.ground_z
        boxes.append((x, y - width / 2, z + 0.2, x + length, y + width / 2, z + 0.95))
        boxes.append((x + 0.8, y - width / 2 + 0.1, z + 0.95, x + length - 1.0, y + width / 2 - 0.1, z + 1.45))
        colors += [3, 3]

    def bounds(self) -> list[tuple[float, ...]]:
        """Axis-aligned bounds ``(xmin, ymin, zmin, xmax, ymax, zmax)`` of every primitive, in ``cast``'s order."""
        out = list(self.boxes)
        out += [(x - r, y - r, self.ground_z, x + r, y + r, top) for x, y, r, top, _ in self.cylinders]
        out += [(x - r, y - r, z - r, x + r, y + r, z + r) for x, y, z, r in self.spheres]
        return out

    def cast(
        self, origin: torch.Tensor, dirs: torch.Tensor, candidates: list[torch.Tensor | None] | None = None
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Nearest hit of rays ``origin (3,) + t dirs (R, 3)``: ``(t (R,), primitive (R,), normal (R, 3))``.

        ``t`` is ``inf`` for a miss; primitive ``-1`` is the ground, then boxes, cylinders and spheres in order.
        ``candidates[i]``, when given, holds the indices of the only rays that can hit primitive ``i`` (a culling
        the caller derives from :meth:`bounds`); ``None`` tests every ray.
        """
        # One primitive at a time with a running nearest hit: (R,) temporaries instead of (R, primitives, 3) ones.
        o = [float(v) for v in origin]
        n_rays = len(dirs)
        best_t = torch.where(dirs[:, 2] < -1e-9, (self.ground_z - o[2]) / dirs[:, 2], math.inf)
        best = torch.full((n_rays,), -1, dtype=torch.int64, device=dirs.device)

        inv = 1.0 / torch.where(dirs.abs() < 1e-9, torch.full_like(dirs, 1e-9), dirs)
        columns = [dirs[:, k].contiguous() for k in range(3)] + [inv[:, k].contiguous() for k in range(3)]

        def rays(index: int) -> tuple[torch.Tensor | None, list[torch.Tensor]]:
            subset = None if candidates is None else candidates[index]
            if subset is None:
                return None, columns
            return subset, [c.index_select(0, subset) for c in columns]

        def keep_closer(subset: torch.Tensor | None, t_hit: torch.Tensor, hit: torch.Tensor, index: int) -> None:
            nonlocal best_t, best
            current = best_t if subset is None else best_t.index_select(0, subset)
            closer = hit & (t_hit < current)
            if subset is None:
                best_t = torch.where(closer, t_hit, best_t)
                best = torch.where(closer, index, best)
            else:
                chosen = subset[closer]
                best_t = best_t.index_copy(0, chosen, t_hit[closer])
                best = best.index_fill(0, chosen, index)

        for i, box in enumerate(self.boxes):
            subset, (_, _, _, *inv_axes) = rays(i)
            if subset is not None and subset.numel() == 0:
                continue
            t_near, t_far = None, None
            for k in range(3):
                t_lo, t_hi = (box[k] - o[k]) * inv_axes[k], (box[k + 3] - o[k]) * inv_axes[k]
                lo, hi = torch.minimum(t_lo, t_hi), torch.maximum(t_lo, t_hi)
                t_near = lo if t_near is None else torch.maximum(t_near, lo)
                t_far = hi if t_far is None else torch.minimum(t_far, hi)
            keep_closer(subset, t_near.clamp_min(1e-4), (t_far >= t_near) & (t_far > 1e-4), i)

        first = len(self.boxes)
        for i, (px, py, radius, top, _) in enumerate(self.cylinders):
            subset, (dx, dy, dz, *_) = rays(first + i)
            if subset is not None and subset.numel() == 0:
                continue
            a = (dx * dx + dy * dy).clamp_min(1e-12)
            ox, oy = o[0] - px, o[1] - py
            b = 2.0 * (ox * dx + oy * dy)
            disc = b * b - 4 * a * (ox * ox + oy * oy - radius * radius)
            t_hit = (-b - disc.clamp_min(0).sqrt()) / (2 * a)
            z_hit = o[2] + t_hit * dz
            hit = (disc > 0) & (t_hit > 1e-4) & (z_hit < top) & (z_hit > self.ground_z)
            keep_closer(subset, t_hit, hit, first + i)

        first += len(self.cylinders)
        for i, (cx, cy, cz, radius) in enumerate(self.spheres):
            subset, (dx, dy, dz, *_) = rays(first + i)
            if subset is not None and subset.numel() == 0:
                continue
            oc = (o[0] - cx, o[1] - cy, o[2] - cz)
            b = oc[0] * dx + oc[1] * dy + oc[2] * dz
            disc = b * b - (oc[0] ** 2 + oc[1] ** 2 + oc[2] ** 2 - radius * radius)
            t_hit = -b - disc.clamp_min(0).sqrt()
            keep_closer(subset, t_hit, (disc > 0) & (t_hit > 1e-4), first + i)

        point = origin + best_t.clamp(max=1e6)[:, None] * dirs
        normal = torch.zeros_like(dirs)
        normal[:, 2] = 1.0
        boxes = torch.tensor(self.boxes, dtype=dirs.dtype, device=dirs.device).view(-1, 6)
        is_box = (best >= 0) & (best < len(self.boxes))
        if is_box.any():
            box, p = boxes[best[is_box]], point[is_box]
            face = torch.cat([(p - box[:, :3]).abs(), (p - box[:, 3:]).abs()], dim=1).argmin(dim=1)
            n = torch.zeros_like(p)
            n[torch.arange(len(p), device=p.device), face % 3] = torch.where(face < 3, -1.0, 1.0).to(p.dtype)
            normal[is_box] = n
        is_cylinder = (best >= len(self.boxes)) & (best < first)
        if is_cylinder.any():
            axes = torch.tensor([c[:2] for c in self.cylinders], dtype=dirs.dtype, device=dirs.device)
            radial = point[is_cylinder, :2] - axes[best[is_cylinder] - len(self.boxes)]
            normal[is_cylinder] = torch.cat(
                [radial / radial.norm(dim=1, keepdim=True), torch.zeros_like(radial[:, :1])], 1
            )
        is_sphere = best >= first
        if is_sphere.any():
            centres = torch.tensor([c[:3] for c in self.spheres], dtype=dirs.dtype, device=dirs.device)
            radial = point[is_sphere] - centres[best[is_sphere] - first]
            normal[is_sphere] = radial / radial.norm(dim=1, keepdim=True)
        return best_t, best, normal

    def albedo(self, point: torch.Tensor, primitive: torch.Tensor, normal: torch.Tensor) -> torch.Tensor:
        """RGB albedo ``(R, 3)`` of hit points: textured road, sidewalk, facades, cars, poles and trees.

        Each material is computed on its own points only (index subsets), so texture lookups cost what is visible.
        """

        def sample(name: str, s: torch.Tensor, t: torch.Tensor, scale: float) -> torch.Tensor:
            tex = self.textures[name]
            i = ((t * scale).floor().long() % tex.shape[0]).clamp(0, tex.shape[0] - 1)
            j = ((s * scale).floor().long() % tex.shape[1]).clamp(0, tex.shape[1] - 1)
            return tex[i, j].to(s.dtype)

        out = torch.full((len(point), 3), 0.5, dtype=point.dtype, device=point.device)
        n_boxes, n_cylinders = len(self.boxes), len(self.cylinders)
        box_index = primitive.clamp(0, n_boxes - 1)
        material = torch.where((primitive >= 0) & (primitive < n_boxes), self.box_material[box_index], -1)
        cylinder_kind = torch.tensor([c[4] for c in self.cylinders] or [POLE], device=point.device)
        is_cylinder = (primitive >= n_boxes) & (primitive < n_boxes + n_cylinders)
        kind = torch.where(is_cylinder, cylinder_kind[(primitive - n_boxes).clamp(0, max(n_cylinders - 1, 0))], -1)

        def subset(mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
            index = mask.nonzero().squeeze(1)
            x, y, z = point.index_select(0, index).unbind(1)
            return index, x, y, z

        index, x, y, z = subset(primitive < 0)  # ground: grass, or the road with its markings
        grass = 0.2 + 0.5 * sample("grass", x, y, 60.0)
        ground = torch.stack([grass * 0.6, grass, grass * 0.4], 1)
        road = y.abs() <= self.half_road
        asphalt = 0.25 + 0.25 * sample("gravel", x, y, 40.0)
        lane = (y.abs() < 0.08) & (torch.remainder(x, 6.0) < 3.0)
        edge = (y.abs() - (self.half_road - 0.3)).abs() < 0.08
        asphalt = torch.where(lane | edge, torch.full_like(asphalt, 0.9), asphalt)
        out[index] = torch.where(road[:, None], asphalt[:, None].expand(-1, 3), ground)

        index, x, y, z = subset(material == 1)  # facades: brick, windows, doors
        along = torch.where(normal.index_select(0, index)[:, 0].abs() > 0.5, y, x)
        brick = sample("brick", along, z, 60.0)
        height = z - self.ground_z
        window = (torch.remainder(along, 3.0) < 1.4) & (torch.remainder(height, 3.2) > 1.2) & (height > 1.0)
        wall = torch.where(window, torch.full_like(brick, 0.08), 0.3 + 0.6 * brick)
        door = (torch.remainder(along, 12.0) > 5.0) & (torch.remainder(along, 12.0) < 6.3) & (height < 2.2)
        wall = torch.where(door, torch.full_like(brick, 0.18), wall)
        tint = self.box_tint.to(out.dtype)[box_index.index_select(0, index)]
        out[index] = wall[:, None] * (0.5 + 0.5 * tint)

        index, x, y, _ = subset(material == 2)  # sidewalks
        out[index] = (0.45 + 0.3 * sample("gravel", x, y, 80.0))[:, None].expand(-1, 3)
        index = (material == 3).nonzero().squeeze(1)  # cars: tinted, lighter roofs
        roof = torch.where(normal.index_select(0, index)[:, 2] > 0.5, 0.9, 0.6)
        out[index] = self.box_tint.to(out.dtype)[box_index.index_select(0, index)] * roof[:, None]
        index = (material == SIGN).nonzero().squeeze(1)
        out[index] = self.box_tint.to(out.dtype)[box_index.index_select(0, index)]
        out[kind == POLE] = 0.35
        out[kind == TRUNK] = torch.tensor([0.35, 0.25, 0.15], dtype=out.dtype, device=out.device)
        index, x, y, z = subset(primitive >= n_boxes + n_cylinders)  # tree crowns
        leaves = 0.2 + 0.3 * sample("grass", x + z, y - z, 25.0)
        out[index] = torch.stack([leaves * 0.5, leaves, leaves * 0.35], 1)
        return out

    def shade(self, point: torch.Tensor, primitive: torch.Tensor, normal: torch.Tensor) -> torch.Tensor:
        """Lit RGB ``(R, 3)``: albedo x (ambient + diffuse sun)."""
        light = 0.45 + 0.55 * (normal @ self.sun.to(normal.dtype)).clamp_min(0.0)
        return self.albedo(point, primitive, normal) * light[:, None]


def _corners(bound: tuple[float, ...]) -> torch.Tensor:
    ends = (bound[:3], bound[3:])
    corners = [[ends[i][0], ends[j][1], ends[k][2]] for i in (0, 1) for j in (0, 1) for k in (0, 1)]
    return torch.tensor(corners, dtype=torch.float64)


def _camera_candidates(bounds, T_cam_lidar, rays_xy, image_size, device) -> list[torch.Tensor | None]:
    """Pixel rays that can hit each primitive: those inside the rectangle its bounding-box corners span on z = 1.

    ``rays_xy (H * W, 2)`` is each pixel's ray on the normalized plane (through the lens, if any). Exact for a
    convex shape whose corners all lie in front of the camera; otherwise every ray is kept.
    """
    out: list[torch.Tensor | None] = []
    x, y = rays_xy[:, 0].to(device), rays_xy[:, 1].to(device)
    grid = _pixel_grid(rays_xy, image_size)
    for bound in bounds:
        cam = _corners(bound) @ T_cam_lidar[:3, :3].T + T_cam_lidar[:3, 3]
        if bool((cam[:, 2] <= 0.05).any()):
            out.append(None)
            continue
        x0, x1 = float((cam[:, 0] / cam[:, 2]).min()), float((cam[:, 0] / cam[:, 2]).max())
        y0, y1 = float((cam[:, 1] / cam[:, 2]).min()), float((cam[:, 1] / cam[:, 2]).max())
        if grid is not None:  # the same pixels as the test below, found per row and per column
            column_x, row_y = grid
            cols = ((column_x >= x0) & (column_x <= x1)).nonzero().squeeze(1)
            rows = ((row_y >= y0) & (row_y <= y1)).nonzero().squeeze(1)
            out.append((rows[:, None] * len(column_x) + cols[None, :]).reshape(-1).to(device))
            continue
        inside = (x >= x0) & (x <= x1) & (y >= y0) & (y <= y1)
        out.append(inside.nonzero().squeeze(1))
    return out


def _pixel_grid(rays_xy: torch.Tensor, image_size: tuple[int, int]) -> tuple[torch.Tensor, torch.Tensor] | None:
    """``(x of each column (W,), y of each row (H,))`` when every pixel's ray is ``(x[col], y[row])``, else ``None``.

    True of a pinhole camera without skew; a lens bends the rows and columns, and then every pixel is tested.
    """
    height, width = image_size
    xy = rays_xy.view(height, width, 2)
    column_x, row_y = xy[0, :, 0], xy[:, 0, 1]
    if torch.equal(xy[..., 0], column_x.expand(height, width)) and torch.equal(
        xy[..., 1], row_y[:, None].expand(height, width)
    ):
        return column_x, row_y
    return None


def _lidar_candidates(bounds, azimuth: torch.Tensor, elevation: torch.Tensor, device) -> list[torch.Tensor | None]:
    """Beam rays that can hit each primitive: the azimuth columns and beam rows its bounding box spans.

    Columns lie between the corners' azimuths; rows between the lowest and highest elevation of any point of the box
    (from its nearest and farthest horizontal distance to the LiDAR). Exact for a convex shape away from the vertical
    axis through the LiDAR that spans less than 180 degrees of azimuth; otherwise every ray is kept. ``azimuth``
    holds the increasing column azimuths and ``elevation`` the beam elevations, in radians.
    """
    columns = len(azimuth)
    out: list[torch.Tensor | None] = []
    for bound in bounds:
        if bound[0] <= 0.0 <= bound[3] and bound[1] <= 0.0 <= bound[4]:
            out.append(None)
            continue
        corners = _corners(bound)
        angles = torch.atan2(corners[:, 1], corners[:, 0])
        lo, hi = float(angles.min()), float(angles.max())
        if hi - lo > math.pi:
            out.append(None)
            continue
        c0 = max(int(torch.searchsorted(azimuth, torch.tensor(lo, dtype=azimuth.dtype))) - 1, 0)
        c1 = min(int(torch.searchsorted(azimuth, torch.tensor(hi, dtype=azimuth.dtype))) + 1, columns)
        cols = torch.arange(c0, c1, device=device)
        near = math.hypot(max(bound[0], 0.0, -bound[3]), max(bound[1], 0.0, -bound[4]))  # footprint to the axis
        far = float(corners[:, :2].norm(dim=1).max())
        bottom = math.atan2(bound[2], far if bound[2] > 0 else near)
        top = math.atan2(bound[5], near if bound[5] > 0 else far)
        margin = 1e-4
        rows = ((elevation >= bottom - margin) & (elevation <= top + margin)).nonzero().squeeze(1).to(device)
        out.append((rows[:, None] * columns + cols[None, :]).reshape(-1))
    return out


class SyntheticFrames(Sequence[Frame]):
    """Procedural street scenes as :class:`~kcalib.data.frame.Frame` objects, one per index, reproducible per seed.

    Frame ``i`` is scene ``seed + i``: its layout, rig (``T_cam_lidar``, LiDAR height, focal length) and noise all
    derive from that number. The output is exactly what the loaders return.

    Args:
        length: number of frames.
        seed: seed of frame 0.
        config: camera, LiDAR and rig settings.
        device: where the ray casting runs (float32; a GPU when given one). Frames are returned on the CPU, like
            the loaders'. The random draws are made on the CPU, so a seed gives the same scene on every device.

    ``benchmarks/simulator.py`` times it.

    Example:
        >>> frames = SyntheticFrames(2, config=SimulatorConfig(image_size=(60, 200), focal=120.0, beams=16))
        >>> frame = frames[0]
        >>> frame.image.shape, frame.points.shape[1]
        (torch.Size([3, 60, 200]), 4)
    """

    def __init__(
        self, length: int, seed: int = 0, config: SimulatorConfig | None = None, device: str | torch.device = "cpu"
    ) -> None:
        if length < 0:
            raise ValueError(f"length must be >= 0, got {length}")
        self.length, self.seed, self.config = length, seed, config or SimulatorConfig()
        self.device = torch.device(device)

    def __len__(self) -> int:
        return self.length

    def __getitem__(self, index: int) -> Frame:  # type: ignore[override]
        if not 0 <= index < self.length:
            raise IndexError(f"index {index} out of range for {self.length} frames")
        cfg, seed = self.config, self.seed + index
        rng = np.random.default_rng(seed)
        height, width = cfg.image_size
        device = self.device
        scene = _Scene(rng, rng.uniform(*cfg.lidar_height), device)
        mount = vec_to_transform(
            torch.from_numpy(np.radians(rng.uniform(-cfg.mount_rot_deg, cfg.mount_rot_deg, 3))),
            torch.from_numpy(rng.uniform(-cfg.lever_arm_m, cfg.lever_arm_m, 3)),
        )
        T_cam_lidar = mount @ _NOMINAL_CAM_FROM_LIDAR
        focal = cfg.focal * (1.0 + rng.uniform(-cfg.focal_jitter, cfg.focal_jitter))
        K = torch.tensor(
            [[focal, 0.0, (width - 1) / 2.0], [0.0, focal, (height - 1) / 2.0], [0.0, 0.0, 1.0]], dtype=torch.float64
        )

        # Camera rays through pixel centres, into the LiDAR frame.
        T_lidar_cam = invert_transform(T_cam_lidar)
        rows, cols = torch.meshgrid(
            torch.arange(height, dtype=torch.float64), torch.arange(width, dtype=torch.float64), indexing="ij"
        )
        lens = None
        if cfg.distortion is not None:
            lens = Camera(K, torch.tensor(cfg.distortion, dtype=torch.float64), cfg.camera_model, (height, width))
        pixels = torch.stack([cols, rows], -1).reshape(1, -1, 2)
        xy = (lens or Camera(K)).undistort(pixels)[0]  # the ray of each pixel centre, on the z = 1 plane
        rays_cam = torch.cat([xy, torch.ones_like(xy[:, :1])], -1)
        dirs = rays_cam @ T_lidar_cam[:3, :3].T
        dirs = (dirs / dirs.norm(dim=1, keepdim=True)).float().to(device)
        origin = T_lidar_cam[:3, 3].float().to(device)
        t, prim, normal = scene.cast(
            origin, dirs, _camera_candidates(scene.bounds(), T_cam_lidar, xy, (height, width), device)
        )
        sky = torch.tensor([0.55, 0.7, 0.9], device=device).expand(len(dirs), 3)
        point = origin + t.clamp(max=1e6)[:, None] * dirs
        rgb = torch.where(torch.isinf(t)[:, None], sky, scene.shade(point, prim, normal))
        noise = torch.from_numpy(rng.normal(0.0, 0.01, size=tuple(rgb.shape)).astype(np.float32)).to(device)
        image = (rgb + noise).clamp(0, 1).reshape(height, width, 3).permute(2, 0, 1).float().cpu()

        # The spinning LiDAR at the origin of its own frame.
        elevation = torch.deg2rad(torch.linspace(*cfg.elevation_deg, cfg.beams, dtype=torch.float64))
        azimuth = torch.deg2rad(torch.arange(-180.0, 180.0, cfg.azimuth_step_deg, dtype=torch.float64))
        el, az = torch.meshgrid(elevation, azimuth, indexing="ij")
        beams = torch.stack([el.cos() * az.cos(), el.cos() * az.sin(), el.sin()], -1).reshape(-1, 3).float().to(device)
        lidar_candidates = _lidar_candidates(scene.bounds(), azimuth, elevation, device)
        t, prim, normal = scene.cast(torch.zeros(3, device=device), beams, lidar_candidates)
        returned = torch.from_numpy(rng.random(len(t)) >= cfg.dropout).to(device)
        keep = torch.isfinite(t) & (t < cfg.max_range) & returned
        noise_m = rng.normal(0.0, cfg.range_noise_m, size=int(keep.sum())).astype(np.float32)
        rng_m = t[keep] + torch.from_numpy(noise_m).to(device)
        xyz = beams[keep] * rng_m[:, None]
        albedo = scene.albedo(xyz, prim[keep], normal[keep]).mean(1)
        intensity = (albedo * (normal[keep] * -beams[keep]).sum(1).abs()).clamp(0, 1)
        points = torch.cat([xyz, intensity[:, None]], dim=1).float().cpu()
        distortion = None if lens is None or lens.distortion is None else lens.distortion.float()
        return Frame(image, points, K.float(), T_cam_lidar.float(), f"synthetic/{seed}", distortion, cfg.camera_model)
