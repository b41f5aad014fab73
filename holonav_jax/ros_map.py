"""ROS map_server maps (a PGM image + a YAML file) to and from this project's occupancy grids.

The reading follows ROS 1 map_server's `trinary` mode: a pixel's occupancy is `(255 - p) / 255` (`p / 255`
with `negate: 1`); above `occupied_thresh` the cell is occupied, below `free_thresh` free, in between
unknown. The image's first row is the map's top edge, so rows are flipped: row 0 of the returned grid
is the row at the map origin's y, as everywhere in this project (DESIGN.md conventions). Writing follows
map_saver: occupied 0, free 254, unknown 205, thresholds 0.65 / 0.196. Plain numpy, not jitted: maps are
read once, before anything is compiled.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import NamedTuple

import numpy as np
import yaml

# map_saver's pixel values and thresholds (ROS 1 map_server, map_saver.cpp).
SAVED_OCCUPIED, SAVED_FREE, SAVED_UNKNOWN = 0, 254, 205
SAVED_OCCUPIED_THRESH, SAVED_FREE_THRESH = 0.65, 0.196


class MapFileError(ValueError):
    """A map file that cannot be read; the message names the file and what is wrong."""


class RosMap(NamedTuple):
    occupied: np.ndarray  # bool[H, W], True = occupied, row 0 at the origin's y (flipped from the image)
    unknown: np.ndarray  # bool[H, W]: between the thresholds (neither free nor occupied)
    resolution: float  # m per cell
    origin: tuple[float, float, float]  # (x m, y m, yaw rad) of the lower-left corner of cell (0, 0)


def read_pgm(path: Path) -> np.ndarray:
    """uint8[H, W] pixels (scaled to 0..255) of a binary (P5) or plain (P2) PGM file, first row at the top."""
    try:
        data = Path(path).read_bytes()
    except OSError as err:
        raise MapFileError(f"{path}: cannot read the map's image ({err.strerror})") from None
    if data[:2] not in (b"P5", b"P2"):
        raise MapFileError(f"{path}: not a PGM image (it starts with {data[:8]!r}; only P5 and P2 PGM are read: "
                           "convert other formats, e.g. PNG, to PGM first)")
    tokens, pos = [], 0
    while len(tokens) < 4:  # magic, width, height, maxval; '#' starts a comment to the end of the line
        while pos < len(data) and data[pos:pos + 1].isspace():
            pos += 1
        if data[pos:pos + 1] == b"#":
            pos = data.find(b"\n", pos) + 1 or len(data)
            continue
        end = pos
        while end < len(data) and not data[end:end + 1].isspace() and data[end:end + 1] != b"#":
            end += 1
        if end == pos:
            raise MapFileError(f"{path}: the PGM header ends early")
        tokens.append(data[pos:end])
        pos = end
    magic = tokens[0]
    try:
        width, height, maxval = (int(t) for t in tokens[1:])
    except ValueError:
        raise MapFileError(f"{path}: the PGM header's width, height and maxval must be integers") from None
    if width < 1 or height < 1 or not 1 <= maxval <= 65535:
        raise MapFileError(f"{path}: PGM size {width} x {height}, maxval {maxval} out of range")
    dtype = np.dtype(np.uint8) if maxval < 256 else np.dtype(">u2")  # 16-bit PGM is big-endian
    count = width * height
    short = MapFileError(f"{path}: the PGM holds fewer than {width} x {height} pixels")
    if data[pos:pos + 1] == b"#":  # a comment after maxval runs to the newline that ends the header
        pos = data.find(b"\n", pos)
        if pos < 0:
            raise MapFileError(f"{path}: the PGM header ends early")
    if magic == b"P5":
        body = data[pos + 1:]  # exactly one whitespace character follows maxval
        if len(body) < count * dtype.itemsize:
            raise short
        pixels = np.frombuffer(body, dtype, count=count).astype(np.int64)
    else:
        values = data[pos:].split()
        if len(values) < count:
            raise short
        try:
            pixels = np.array([int(v) for v in values[:count]], np.int64)
        except ValueError:
            raise MapFileError(f"{path}: the plain PGM's pixels must be integers") from None
    if pixels.max() > maxval:
        raise MapFileError(f"{path}: a pixel value {int(pixels.max())} exceeds the PGM's maxval {maxval}")
    pixels = pixels.reshape(height, width)
    if maxval != 255:  # map_server reads 8-bit values: scale to 0..255
        pixels = np.round(pixels * 255.0 / maxval)
    return pixels.astype(np.uint8)


def load(yaml_path: str | Path) -> RosMap:
    """The map described by a map_server YAML file (its `image` relative to the YAML's folder)."""
    yaml_path = Path(yaml_path)
    try:
        meta = yaml.safe_load(yaml_path.read_text())
    except (OSError, yaml.YAMLError) as err:
        raise MapFileError(f"{yaml_path}: cannot read the map's YAML ({err})") from None
    except UnicodeDecodeError:
        raise MapFileError(f"{yaml_path}: not a text file; give the map's .yaml, not its image") from None
    if not isinstance(meta, dict):
        raise MapFileError(f"{yaml_path}: expected a mapping with image, resolution, origin, ...")
    missing = [k for k in ("image", "resolution", "origin", "occupied_thresh", "free_thresh") if k not in meta]
    if missing:
        raise MapFileError(f"{yaml_path}: missing {', '.join(missing)}")
    mode = meta.get("mode", "trinary")
    if mode != "trinary":
        raise MapFileError(f"{yaml_path}: mode {mode!r}: only map_server's default 'trinary' mode is read")
    resolution = _number(yaml_path, meta, "resolution")
    occupied_thresh, free_thresh = _number(yaml_path, meta, "occupied_thresh"), _number(yaml_path, meta, "free_thresh")
    if not 0 < resolution < math.inf:
        raise MapFileError(f"{yaml_path}: resolution must be a finite number > 0 m, got {resolution}")
    if not 0 <= free_thresh <= occupied_thresh <= 1:
        raise MapFileError(f"{yaml_path}: need 0 <= free_thresh <= occupied_thresh <= 1, got {free_thresh}, "
                           f"{occupied_thresh}")
    origin = meta["origin"]
    try:
        origin = tuple(float(v) for v in origin)
    except (TypeError, ValueError):
        origin = None
    if origin is None or len(origin) != 3 or not all(map(math.isfinite, origin)):
        raise MapFileError(f"{yaml_path}: origin must be [x, y, yaw] (numbers, m and rad), got {meta['origin']!r}")
    negate = meta.get("negate", 0)
    if negate not in (0, 1):  # map_server reads an int; YAML's true / false compare equal to 1 / 0
        raise MapFileError(f"{yaml_path}: negate must be 0 or 1, got {negate!r}")
    pixels = read_pgm(yaml_path.parent / str(meta["image"])).astype(np.float64)
    occupancy = pixels / 255.0 if negate else (255.0 - pixels) / 255.0
    occupied = occupancy > occupied_thresh
    unknown = ~occupied & ~(occupancy < free_thresh)
    return RosMap(occupied=np.flipud(occupied), unknown=np.flipud(unknown), resolution=resolution,
                  origin=origin)


def _number(yaml_path: Path, meta: dict, key: str) -> float:
    """`meta[key]` as a float; MapFileError naming the file and the key if it is not a number."""
    value = meta[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise MapFileError(f"{yaml_path}: {key} must be a number, got {value!r}")
    return float(value)


# Relative slack when comparing cell edges: edges that meet to within float rounding (0.05 m into 0.1 m
# cells, or a resolution stored in float32) are the same edge. Relative to the edge's coordinate (at least
# one cell), since the rounding error of `count * resolution` grows with the count.
EDGE_REL_TOL = 1e-6
# Resolutions closer than this (relative) are the same: the map is used as it is, not resampled.
SAME_RESOLUTION_REL_TOL = 1e-6


def _slack(x):
    """The slack, in the units of `x` (cells), for an edge at coordinate `x` (a float or an array)."""
    return EDGE_REL_TOL * np.maximum(1.0, np.abs(x))


def _same_resolution(source_res: float, target_res: float) -> bool:
    return math.isclose(source_res, target_res, rel_tol=SAME_RESOLUTION_REL_TOL)


def _cells(count: int, source_res: float, target_res: float) -> int:
    """Target cells that cover `count` source cells along one axis."""
    if _same_resolution(source_res, target_res):
        return count
    x = count * source_res / target_res
    return max(1, math.ceil(x - float(_slack(x))))


def resampled_shape(m: RosMap, resolution: float) -> tuple[int, int]:
    """(rows, columns) of the map resampled to cells of `resolution` m (`resample`), computed without
    resampling (a map of the wrong resolution can be huge once resampled)."""
    if not (0 < resolution < math.inf):
        raise ValueError(f"map.resolution must be a finite number > 0 m, got {resolution}")
    rows, cols = m.occupied.shape
    return _cells(rows, m.resolution, resolution), _cells(cols, m.resolution, resolution)


def _overlaps(count: int, source_res: float, target_res: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For the target cells along one axis: the first and one-past-last source cell each overlaps, and
    whether it reaches beyond the source's `count` cells (int[n], int[n], bool[n])."""
    n = _cells(count, source_res, target_res)
    edges = np.arange(n + 1) * (target_res / source_res)  # target cell edges in source cells
    lo = np.floor(edges[:-1] + _slack(edges[:-1])).astype(np.int64)
    hi = np.ceil(edges[1:] - _slack(edges[1:])).astype(np.int64)
    return np.minimum(lo, count - 1), np.clip(hi, lo + 1, count), edges[1:] > count + _slack(count)


def resample(m: RosMap, resolution: float) -> RosMap:
    """The map on cells of `resolution` m, conservatively: a cell is occupied if any source cell it
    overlaps is occupied, else unknown if any is unknown or it reaches beyond the map's edge, else free.
    The origin (the lower-left corner) stays; the map may grow by part of a cell at its top and right."""
    resampled_shape(m, resolution)  # checks the resolution
    if _same_resolution(m.resolution, resolution):
        return m
    rows, cols = (_overlaps(n, m.resolution, resolution) for n in m.occupied.shape)

    def any_in(mask: np.ndarray) -> np.ndarray:  # per target cell: does `mask` hold any overlapped cell
        sums = np.zeros((mask.shape[0] + 1, mask.shape[1] + 1), np.int64)
        sums[1:, 1:] = mask.astype(np.int64).cumsum(0).cumsum(1)
        r0, r1, c0, c1 = rows[0][:, None], rows[1][:, None], cols[0][None, :], cols[1][None, :]
        return (sums[r1, c1] - sums[r0, c1] - sums[r1, c0] + sums[r0, c0]) > 0

    occupied = any_in(m.occupied)
    unknown = ~occupied & (any_in(m.unknown) | rows[2][:, None] | cols[2][None, :])
    return RosMap(occupied=occupied, unknown=unknown, resolution=float(resolution), origin=m.origin)


def fit(m: RosMap, size: int, resolution: float, unknown_is_occupied: bool = True) -> np.ndarray:
    """bool[size, size]: the map's occupied cells (and its unknown ones, unless `unknown_is_occupied` is
    False) in the lower-left corner of a `size`-cell square grid, the rest occupied; a grid for
    `NavEnv.params_on_map` with `size = map.size` and `resolution = map.resolution` (metres per cell).
    A map with other cells is resampled first (`resample`: any occupied part occupies a cell). Poses on
    it are relative to the map's origin; its yaw is not applied (as in much of ROS)."""
    height, width = resampled_shape(m, resolution)
    if height > size or width > size:
        raise ValueError(f"map.size: the map is {height} x {width} cells of {resolution} m, more than map.size "
                         f"({size}); set map.size >= {max(height, width)}")
    m = resample(m, resolution)
    grid = np.ones((size, size), bool)
    grid[:height, :width] = m.occupied | (m.unknown if unknown_is_occupied else False)
    return grid


def save(yaml_path: str | Path, occupied: np.ndarray, resolution: float, unknown: np.ndarray | None = None,
         origin: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> None:
    """Write `occupied` (bool[H, W], row 0 at the origin's y) as map_saver would: `<name>.pgm` beside
    `<name>.yaml`, creating the folder if needed. Refuses to overwrite either file."""
    yaml_path = Path(yaml_path)
    image = yaml_path.with_suffix(".pgm")
    for path in (yaml_path, image):
        if path.exists():
            raise FileExistsError(f"{path} exists; not overwritten")
    occupied = np.asarray(occupied, bool)
    if occupied.ndim != 2:
        raise ValueError(f"occupied must be a 2-D grid, got shape {occupied.shape}")
    if not (resolution > 0 and math.isfinite(resolution)):
        raise ValueError(f"resolution must be > 0 m, got {resolution}")
    pixels = np.full(occupied.shape, SAVED_FREE, np.uint8)
    if unknown is not None:
        pixels[np.asarray(unknown, bool)] = SAVED_UNKNOWN
    pixels[occupied] = SAVED_OCCUPIED
    height, width = pixels.shape
    yaml_path.parent.mkdir(parents=True, exist_ok=True)
    image.write_bytes(b"P5\n# holonav_jax\n%d %d\n255\n" % (width, height) + np.flipud(pixels).tobytes())
    yaml_path.write_text(yaml.safe_dump({
        "image": image.name, "resolution": float(resolution), "origin": [float(v) for v in origin],
        "negate": 0, "occupied_thresh": SAVED_OCCUPIED_THRESH, "free_thresh": SAVED_FREE_THRESH}, sort_keys=False))
