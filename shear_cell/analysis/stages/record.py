"""Stage 1, the record: encoder chunks -> torque estimate, angle grid, slip events, per-block sums.

Per-sample work (the torque estimator the ``torque_estimator`` node runs,
the slip detector, velocity histogram, velocity-binned torque sums,
stationary points, resampling on the plate-angle grid) runs chunk by chunk
with bounded state, so memory does not grow with the bag's duration except
for what is kept, which grows with the plate travel, not with the samples:
the series on the plate-angle grid (torque and velocity, 16 bytes per grid
step, 16 MB per 1000 rad at 1 mrad; the grid angle itself is k * step and
is not stored), the time and spring stretch there for the mean velocity
(:class:`StretchSeries`, 16 more bytes per grid step, kept only until
``min_events`` slip events are complete, after which the mean velocity
does not read them), the event list and stationary points, and per-sample
sums on short plate-angle "base blocks" (``BASE_BLOCK_STEPS`` grid steps;
float32 cells of velocity bin x 4 sums, about 19 MB per 1000 rad with 60
bins) that the bootstrap later merges into its blocks (the block length
depends on the correlation angle, known only at the end). Everything kept
grows in memory maps of its own (:class:`_Column`), not in per-chunk
pieces on the malloc heap, where it pinned the pages that each chunk's
work freed (the heap grew with the record by about as much as what was
kept), and needs no join at the end. The likelihood grid (torque and
velocity in float32, 8 bytes per ``friction_grid_step``: 40 MB per 1000 rad
at 0.2 mrad) is not kept in memory: it goes to a temporary file
(:class:`_SpilledGrid`) and is read back thinned to the points the
likelihood fits (every m-th, the first ``friction_max_points``).
"""
from __future__ import annotations

import dataclasses
import io
import math
import mmap
import tempfile
from dataclasses import dataclass

import numpy as np

from shear_cell.analysis.friction_fit import BinnedMeans, VelocityBins
from shear_cell.analysis.option_fields import chain_post_init, is_int, is_pos, option, require
from shear_cell.analysis.velocity import StreamingVelocityHistogram, VelocityPDF
from shear_cell.errors import AnalysisError, ParameterError
from shear_cell.estimator import StreamingAngleResampler, StreamingTorqueEstimator, TorqueEstimate
from shear_cell.statistics import SlipEvents, StreamingSlipDetector
from shear_cell.statistics.threshold import velocity_noise_floor

__all__ = ["BASE_BLOCK_STEPS", "Accumulator", "AngleSeries", "EstimatorOptions", "RecordInfo", "StretchSeries",
           "slip_threshold"]

#: per-sample sums are kept on plate-angle base blocks of this many grid steps
BASE_BLOCK_STEPS = 50
#: the array fields of SlipEvents, in the order of SlipEvents.from_columns
_EVENT_FIELDS = tuple(f.name for f in dataclasses.fields(SlipEvents) if f.name != "velocity_threshold")


@dataclass(frozen=True)
class EstimatorOptions:
    """Options of the torque estimator, the angle grid and the slip detector."""

    window: int = option(51, "Savitzky-Golay window of the torque estimator (samples, odd, >= 5)")
    polyorder: int = option(3, "Savitzky-Golay polynomial order, in [2, window)")
    grid_step: float = option(1e-3, "uniform plate-angle grid of the angle statistics (1 mrad as in the "
                              "experiment)", "rad")
    velocity_threshold: float | None = option(
        None, "a slip starts at v > threshold; null = the encoder's noise floor "
        "(statistics.threshold.velocity_noise_floor: what quantization alone cannot reach)", "rad/s")
    release_fraction: float = option(0.5, "a slip ends at v <= release_fraction * threshold (hysteresis), "
                                     "in [0, 1]")
    resolution: float | None = option(None, "encoder resolution for the automatic threshold; null = the "
                                      "bag's scene", "rad")
    kappa: float | None = option(None, "spring stiffness; null = the bag's scene", "N m/rad")
    inertia: float | None = option(None, "moment of inertia; null = the bag's scene", "kg m^2")
    rate: float | None = option(None, "encoder sample rate; null = the scene, else from the stamps", "Hz")
    chunk_size: int = option(100_000, "messages decoded at a time (memory)")

    def __post_init__(self) -> None:
        require(self, "window", is_int(self.window, 5) and self.window % 2 == 1, "an odd integer >= 5 (samples)")
        require(self, "polyorder", is_int(self.polyorder, 2) and self.polyorder < self.window,
                "an integer in [2, window)")
        require(self, "grid_step", is_pos(self.grid_step), "a grid step > 0 (rad)")
        for key in ("velocity_threshold", "resolution", "inertia"):
            require(self, key, is_pos(getattr(self, key), allow_zero=True, allow_none=True), "null or a value >= 0")
        for key in ("kappa", "rate"):
            require(self, key, is_pos(getattr(self, key), allow_none=True), "null or a value > 0")
        require(self, "release_fraction", is_pos(self.release_fraction, allow_zero=True)
                and self.release_fraction <= 1, "a fraction in [0, 1]")
        require(self, "chunk_size", is_int(self.chunk_size, 2), "an integer >= 2")
        chain_post_init(self, EstimatorOptions)


def slip_threshold(opts: EstimatorOptions, resolution: float | None, rate: float) -> float:
    """The velocity threshold (rad/s): the option, else the noise floor of the encoder ``resolution`` (rad).

    Raises
    ------
    ParameterError
        Neither a threshold nor a resolution.
    """
    if opts.velocity_threshold is not None:
        return float(opts.velocity_threshold)
    res = opts.resolution if opts.resolution is not None else resolution
    if res is None:
        raise ParameterError("analysis.velocity_threshold", None,
                             "a threshold (rad/s), or an encoder resolution to derive it from "
                             "(--set resolution=3e-5, options.resolution or the bag's scene)")
    return velocity_noise_floor(res, rate, opts.window, opts.polyorder)


@dataclass(frozen=True)
class AngleSeries:
    """Series on the uniform plate-angle grid phi_k = k step, k = first, first + 1, ...

    Attributes
    ----------
    tau : ndarray
        Estimated torque (N m).
    v : ndarray
        Estimated plate velocity (rad/s).
    step : float
        Grid step (rad).
    first : int
        k of the first grid angle.

    The grid angles (:attr:`phi`, rad) are computed when asked for, as the
    resampler computes them (``k * step``, the same floats), not stored.
    """

    tau: np.ndarray
    v: np.ndarray
    step: float
    first: int = 0

    def __len__(self) -> int:
        return int(self.tau.size)

    @property
    def phi(self) -> np.ndarray:
        """Grid angles k step (rad), a new array at each call."""
        return np.arange(self.first, self.first + len(self)) * self.step

    def angle(self, i: int) -> float:
        """Grid angle of point ``i`` (rad; negative ``i`` from the end, as indexing)."""
        n = len(self)
        if not -n <= i < n:
            raise IndexError(f"grid point {i} of {n}")
        return float((self.first + (i % n)) * self.step)


@dataclass(frozen=True)
class StretchSeries:
    """Time (s) and smoothed spring stretch theta_D - phi (rad) at each grid angle of the
    :class:`AngleSeries` (same length): what the mean velocity's fallback window uses."""

    t: np.ndarray
    stretch: np.ndarray


@dataclass(frozen=True)
class RecordInfo:
    """What was analysed: constants, sample counts, spans (SI units).

    Attributes
    ----------
    kappa, inertia, rate : float
        N m/rad, kg m^2, Hz.
    velocity_threshold, release_threshold : float
        Slip start / end levels (rad/s).
    n_samples : int
        Encoder samples.
    duration : float
        Time span (s).
    phi_first, phi_last : float
        Plate angle at the first and last sample (rad).
    """

    kappa: float
    inertia: float
    rate: float
    velocity_threshold: float
    release_threshold: float
    n_samples: int
    duration: float
    phi_first: float
    phi_last: float

    @property
    def angle_span(self) -> float:
        """Plate travel (rad)."""
        return self.phi_last - self.phi_first


@dataclass(frozen=True)
class BaseBlockSums:
    """Per-sample sums on base blocks of ``length`` rad from ``origin``: moving and total samples,
    and velocity-binned (count, sum v, sum tau, sum tau^2) of the moving samples, shape (blocks, bins, 4)."""

    origin: float
    length: float
    samples: np.ndarray
    moving: np.ndarray
    binned: np.ndarray

    def centres(self) -> np.ndarray:
        """Plate angle at the centre of each base block (rad)."""
        return self.origin + (np.arange(self.samples.size) + 0.5) * self.length


#: a private anonymous map where the platform has the flags (a forked process then gets a copy, as with malloc)
_PRIVATE = {"flags": mmap.MAP_PRIVATE | mmap.MAP_ANONYMOUS} if hasattr(mmap, "MAP_ANONYMOUS") else {}


class _Column:
    """A 1-D array growing at its end, kept in an anonymous memory map of its own (not on the malloc heap).

    The kept series grow by a few kB per chunk of samples while each chunk's
    work allocates and frees MBs; appended as pieces on the heap they sat
    between the freed blocks and held the heap's pages resident (about as
    much again as the series, growing with the record). Here the array lives
    in a memory map doubled when full (the old map is unmapped once copied;
    pages never written take no memory) and :meth:`array` is a view of it:
    no join at the end, no second copy.
    """

    def __init__(self, dtype: type[np.generic]) -> None:
        self.dtype = np.dtype(dtype)
        self.n = 0
        self._buf = self._alloc(0)
        self._view: np.ndarray | None = None

    def _alloc(self, n: int) -> np.ndarray:
        size = max(n * self.dtype.itemsize, mmap.PAGESIZE)
        return np.frombuffer(mmap.mmap(-1, size, **_PRIVATE), dtype=self.dtype)

    def extend(self, values: np.ndarray) -> None:
        """Append ``values`` (cast to the column's dtype, as ``astype`` does)."""
        need = self.n + values.size
        if need > self._buf.size:
            grown = self._alloc(max(need, 2 * self._buf.size))
            grown[:self.n] = self._buf[:self.n]
            self._buf = grown
        self._buf[self.n:need] = values
        self.n = need
        self._view = None

    def clear(self) -> None:
        """Drop the values (the map is unmapped once no view of it is left)."""
        self.n = 0
        self._buf = self._alloc(0)
        self._view = None

    def array(self) -> np.ndarray:
        """The values (the same view until the next :meth:`extend`)."""
        if self._view is None:
            self._view = self._buf[:self.n]
        return self._view


#: one point of the likelihood grid as the record stage spills it: torque (N m) and velocity (rad/s), float32
_PAIR = np.dtype([("tau", "<f4"), ("v", "<f4")])
#: points of the likelihood grid read back at once (times the stride)
_READ_POINTS = 1 << 16


class _SpilledGrid:
    """The likelihood grid, appended to an unnamed temporary file instead of resident memory, read back thinned.

    The likelihood fits every m-th point of it, the first ``friction_max_points``
    (:func:`~shear_cell.analysis.stages.friction.fit_likelihood`), and m is
    known only once the record is complete (from the grid velocities); the
    rest of the analysis reads only its largest velocity, kept as the record
    goes. Written with ``write`` (the kernel's page cache, not this
    process's memory); where no temporary file can be made it stays in
    memory. Values are the float32 casts a float32 array would hold.
    """

    def __init__(self) -> None:
        self._file: io.BufferedRandom | io.BytesIO | None = None
        self.n = 0
        self.v_max = -math.inf

    def extend(self, tau: np.ndarray, v: np.ndarray) -> None:
        """Append points (torque N m, velocity rad/s)."""
        if tau.size == 0:
            return
        if self._file is None:
            try:
                self._file = tempfile.TemporaryFile()  # noqa: SIM115 (held open with the grid; clear() closes it)
            except OSError:
                self._file = io.BytesIO()
        rec = np.empty(tau.size, dtype=_PAIR)
        rec["tau"], rec["v"] = tau, v
        try:
            self._file.write(rec.tobytes())
        except OSError as err:
            raise AnalysisError(
                f"likelihood grid: cannot write its temporary file in {tempfile.gettempdir()} ({err}); point TMPDIR "
                f"at a directory with room for 8 bytes per friction_grid_step of plate travel") from err
        self.n += rec.size
        self.v_max = max(self.v_max, float(rec["v"].max()))

    def read(self, stride: int = 1, max_points: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(torque, velocity) of every ``stride``-th point from the first, at most ``max_points`` (float32)."""
        stride = max(1, int(stride))
        count = -(-self.n // stride)
        if max_points is not None:
            count = min(count, max(0, int(max_points)))
        tau, v = np.empty(count, dtype=np.float32), np.empty(count, dtype=np.float32)
        if count == 0 or self._file is None:
            return tau, v
        self._file.flush()
        self._file.seek(0)
        got, block = 0, stride * _READ_POINTS       # blocks start at multiples of the stride
        while got < count:
            rec = np.frombuffer(self._file.read(block * _PAIR.itemsize), dtype=_PAIR)[::stride][:count - got]
            if rec.size == 0:
                raise OSError("the spilled likelihood grid ended early")
            tau[got:got + rec.size], v[got:got + rec.size] = rec["tau"], rec["v"]
            got += rec.size
        self._file.seek(0, io.SEEK_END)
        return tau, v

    def clear(self) -> None:
        """Drop the points (the file is closed and gone)."""
        if self._file is not None:
            self._file.close()
        self._file, self.n, self.v_max = None, 0, -math.inf

    def __del__(self) -> None:
        if getattr(self, "_file", None) is not None:
            self._file.close()   # type: ignore[union-attr]


class _GrowingBlocks:
    """Per-base-block arrays of shape (blocks, cells, columns) that grow with the plate angle.

    Each :meth:`add` keeps the dense piece of the blocks it touched (a chunk
    of samples covers a few blocks); :meth:`used` adds the pieces into one
    float64 array. No growing array is reallocated while the record is read
    (the reallocation held the old and the new array at once). The pieces are
    float32 (half the bytes): counts stay exact (a chunk of more than
    2**24 samples keeps float64) and the sums of one chunk's velocities and
    torques round at 6e-8 relative, far below the scatter of the binned
    means they form. They are stored one after the other in a :class:`_Column`
    per dtype (off the malloc heap, see there), with their place in small
    index lists.
    """

    def __init__(self, cells: int, columns: int) -> None:
        self.cells, self.columns = cells, columns
        self._arenas = {np.dtype(np.float32): _Column(np.float32), np.dtype(np.float64): _Column(np.float64)}
        self._index: list[tuple[int, int, int, np.dtype[np.floating]]] = []  # (first block, blocks, offset, dtype)
        self._whole: np.ndarray | None = None   # the pieces added up by used()
        self.blocks = 0

    @property
    def pieces(self) -> list[tuple[int, np.ndarray]]:
        """(first block, piece of shape (blocks, cells, columns)) of every add, in order."""
        out = [(0, self._whole)] if self._whole is not None else []
        size = self.cells * self.columns
        for lo, nb, at, dtype in self._index:
            flat = self._arenas[dtype].array()[at:at + nb * size]
            out.append((lo, flat.reshape(nb, self.cells, self.columns)))
        return out

    def add(self, block: np.ndarray, cell: np.ndarray, values: np.ndarray) -> None:
        """Add ``values`` (n, columns) at (block, cell) pairs (bincount per column, no python loop per item)."""
        if block.size == 0:
            return
        lo, hi = int(block.min()), int(block.max()) + 1
        flat = (block - lo) * self.cells + cell
        size = (hi - lo) * self.cells
        exact = block.size < 2**24            # float32 counts are exact below 2**24 (see the class docstring)
        piece = np.empty((hi - lo, self.cells, self.columns), dtype=np.float32 if exact else float)
        for c in range(self.columns):
            piece[:, :, c] = np.bincount(flat, values[:, c], minlength=size).reshape(hi - lo, self.cells)
        arena = self._arenas[piece.dtype]
        self._index.append((lo, hi - lo, arena.n, piece.dtype))
        arena.extend(piece.reshape(-1))
        self.blocks = max(self.blocks, hi)

    def used(self, n: int) -> np.ndarray:
        """The first ``n`` blocks (zero-padded), the pieces added up (then kept as one piece)."""
        out = np.zeros((n, self.cells, self.columns))
        for lo, piece in self.pieces:
            k = max(0, min(piece.shape[0], n - lo))
            out[lo:lo + k] += piece[:k]
        if self.blocks <= n:
            self._whole = out
            self._index.clear()
            for arena in self._arenas.values():
                arena.clear()
        return out


class Accumulator:
    """Per-sample streaming stage: bounded state, fed with encoder chunks (s, rad, rad).

    Parameters
    ----------
    kappa, inertia, rate, threshold : float
        N m/rad, kg m^2, Hz, rad/s.
    opts : EstimatorOptions
    friction_grid_step : float or None
        Angle step of the likelihood grid (rad); None: no likelihood grid kept.
    friction_edges : ndarray
        Velocity bin edges of the binned friction means (rad/s).
    stretch_events : int or None
        The time and stretch on the grid (:meth:`stretch_series`) are kept
        only until this many slip events are complete: the mean velocity
        reads them only with fewer events
        (:func:`~shear_cell.analysis.stages.velocity.mean_velocity`), so on a
        record with slips they are not held (16 bytes per grid step). None:
        kept whatever the events.
    """

    def __init__(self, kappa: float, inertia: float, rate: float, threshold: float, opts: EstimatorOptions,
                 friction_grid_step: float | None, friction_edges: np.ndarray, *,
                 stretch_events: int | None = None) -> None:
        self._stretch_events = stretch_events
        self.kappa, self.inertia, self.rate, self.thr = float(kappa), float(inertia), float(rate), float(threshold)
        self.release = self.thr * opts.release_fraction
        self.est = StreamingTorqueEstimator(kappa, inertia, opts.window, opts.polyorder, rate)
        self.det = StreamingSlipDetector(self.thr, self.release)
        self._runs = 0
        self.grid = StreamingAngleResampler(opts.grid_step, 3)
        self.grid_step = float(opts.grid_step)
        self.fgrid = StreamingAngleResampler(friction_grid_step, 2) if friction_grid_step is not None else None
        # float32: 8 bytes a point instead of 16 (the likelihood grid is the densest per-angle buffer); its
        # rounding (6e-8 relative) is far below the estimator noise the likelihood fits, which computes in float64;
        # spilled to a temporary file, read back thinned by the likelihood's stride
        self.f_grid = _SpilledGrid()
        self.f_phi0 = math.nan
        self.vel = StreamingVelocityHistogram(threshold=self.thr)
        self.fric = BinnedMeans(friction_edges)
        self.events = {f: _Column(np.float64) for f in _EVENT_FIELDS}
        self.g_tau, self.g_v, self.g_t, self.g_s = (_Column(np.float64) for _ in range(4))
        self.g_first = 0   # k of the first grid angle k * grid_step
        self.stat_tau = _Column(np.float64)
        self.stat_phi = _Column(np.float64)
        self._carry: tuple[float, float, bool, float, float] | None = None   # t, acc, moving, tau, phi
        self.base_len = BASE_BLOCK_STEPS * self.grid_step
        self.base_origin = math.nan
        nb = friction_edges.size - 1
        self._counts = _GrowingBlocks(1, 2)
        self._binned = _GrowingBlocks(nb, 4)
        self.n = 0
        self.t_first = math.nan
        self.t_last = math.nan
        self.phi_first = math.nan
        self.phi_last = math.nan

    def push(self, t: np.ndarray, theta_d: np.ndarray, phi: np.ndarray) -> None:
        """Add encoder samples (s, rad, rad) in time order."""
        if t.size == 0:
            return
        if self.n == 0:
            self.t_first, self.phi_first = float(t[0]), float(phi[0])
        self.n += t.size
        self.t_last, self.phi_last = float(t[-1]), float(phi[-1])
        self._consume(self.est.push(t, theta_d, phi))

    def finish(self) -> None:
        """Flush the estimator's last samples (the series are kept whole as they grow: no join here)."""
        self._consume(self.est.flush())

    def release_base_blocks(self) -> None:
        """Drop the per-base-block sums (once the friction and velocity stages have used them)."""
        self._counts = _GrowingBlocks(1, 2)
        self._binned = _GrowingBlocks(self._binned.cells, 4)

    def release_friction_grid(self) -> None:
        """Drop the likelihood grid (once the friction stage has used it: with the angle grid the largest
        per-angle buffer, 8 bytes per friction_grid_step)."""
        self.f_grid.clear()

    def _consume(self, e: TorqueEstimate) -> None:
        if len(e) == 0:
            return
        ev = self.det.push(e.t, e.phi, e.v, e.tau)
        for f, col in self.events.items():
            col.extend(getattr(ev, f))
        self.vel.push(e.v)
        moving = self.det.moving
        prev = np.concatenate([[self._carry[2] if self._carry else False], moving[:-1]])
        run = self._runs + np.cumsum(moving & ~prev)
        self._runs = int(run[-1])
        self.fric.push(e.v[moving], e.tau[moving], run[moving])
        self._base_sums(e, moving)
        g = self.grid.push(e.phi, e.t, e.tau, e.v, e.stretch)
        if g.phi.size and self.g_tau.n == 0:
            # the resampler's angles are k * step for consecutive k: the first k is all there is to keep
            self.g_first = int(np.rint(g.phi[0] / self.grid_step))
        self.g_tau.extend(g.values[0])
        self.g_v.extend(g.values[1])
        if self._stretch_events is None or self.n_events < self._stretch_events:
            self.g_s.extend(g.values[2])
            self.g_t.extend(g.t)
        elif self.g_t.n:
            self.release_stretch_series()      # enough slip events: the mean velocity will not read them
        if self.fgrid is not None:
            fg = self.fgrid.push(e.phi, e.t, e.tau, e.v)
            if fg.phi.size and not math.isfinite(self.f_phi0):
                self.f_phi0 = float(fg.phi[0])
            self.f_grid.extend(fg.values[0], fg.values[1])
        self._stationary(e, moving)

    def _base_sums(self, e: TorqueEstimate, moving: np.ndarray) -> None:
        if not math.isfinite(self.base_origin):
            self.base_origin = float(e.phi[0])
        b = np.maximum(np.floor((e.phi - self.base_origin) / self.base_len), 0).astype(np.intp)
        self._counts.add(b, np.zeros(b.size, dtype=np.intp), np.column_stack([np.ones(b.size), moving]))
        bins = np.searchsorted(self.fric.edges, e.v, side="right") - 1
        ok = moving & (bins >= 0) & (bins < self.fric.edges.size - 1)
        tau = e.tau[ok]
        self._binned.add(b[ok], bins[ok], np.column_stack([np.ones(tau.size), e.v[ok], tau, tau * tau]))

    def _stationary(self, e: TorqueEstimate, moving: np.ndarray) -> None:
        """Stationary points of velocity (phi'' = 0) while slipping; the carry links chunks."""
        t, acc, tau, phi = e.t, e.acc, e.tau, e.phi
        if self._carry is not None:
            c = self._carry
            t = np.concatenate([[c[0]], t])
            acc = np.concatenate([[c[1]], acc])
            moving = np.concatenate([[c[2]], moving])
            tau = np.concatenate([[c[3]], tau])
            phi = np.concatenate([[c[4]], phi])
        i = np.flatnonzero((acc[:-1] * acc[1:] < 0) & moving[:-1] & moving[1:])
        f = acc[i] / (acc[i] - acc[i + 1])
        self.stat_tau.extend(tau[i] + f * (tau[i + 1] - tau[i]))
        self.stat_phi.extend(phi[i] + f * (phi[i + 1] - phi[i]))
        self._carry = (float(t[-1]), float(acc[-1]), bool(moving[-1]), float(tau[-1]), float(phi[-1]))

    # ---- results ------------------------------------------------------------------------------------------

    def record(self) -> RecordInfo:
        """Constants and spans of what was pushed."""
        return RecordInfo(self.kappa, self.inertia, self.rate, self.thr, self.release, self.n,
                          self.t_last - self.t_first, self.phi_first, self.phi_last)

    def series(self) -> AngleSeries:
        """The torque and velocity on the plate-angle grid."""
        return AngleSeries(self.g_tau.array(), self.g_v.array(), self.grid_step, self.g_first)

    def stretch_series(self) -> StretchSeries:
        """Time and spring stretch on the plate-angle grid (empty once released)."""
        return StretchSeries(self.g_t.array(), self.g_s.array())

    def release_stretch_series(self) -> None:
        """Drop the time and stretch on the grid (once the velocity stage has used them)."""
        self.g_t.clear()
        self.g_s.clear()

    @property
    def n_events(self) -> int:
        """Slip events completed so far."""
        return next(iter(self.events.values())).n

    def slip_events(self) -> SlipEvents:
        """Every completed slip event."""
        return SlipEvents.from_columns([self.events[f].array() for f in _EVENT_FIELDS], self.thr)

    def stationary(self) -> tuple[np.ndarray, np.ndarray]:
        """(plate angle rad, torque N m) at the stationary points of velocity while slipping."""
        return self.stat_phi.array(), self.stat_tau.array()

    def friction_grid(self, stride: int = 1, max_points: int | None = None) -> tuple[np.ndarray, np.ndarray, float]:
        """(torque N m, velocity rad/s, angle of the first point rad) on the likelihood grid (float32 arrays):
        every ``stride``-th point from the first, at most ``max_points`` of them (read back from the spill)."""
        tau, v = self.f_grid.read(stride, max_points)
        return tau, v, self.f_phi0

    @property
    def friction_v_max(self) -> float:
        """Largest velocity on the whole likelihood grid (rad/s; -inf when it is empty), as float32 holds it."""
        return self.f_grid.v_max

    @property
    def friction_points(self) -> int:
        """Points of the whole likelihood grid."""
        return self.f_grid.n

    def binned(self, min_count: int) -> VelocityBins:
        """Velocity-binned mean torque of the slip samples (bins with >= ``min_count`` samples)."""
        return self.fric.result(min_count)

    def velocity_pdf(self) -> VelocityPDF:
        """Velocity histogram, mean and moving fraction (uniform in time).

        Raises
        ------
        AnalysisError
            No samples.
        """
        return self.vel.result()

    def base_blocks(self) -> BaseBlockSums:
        """Per-base-block sample counts and binned sums (see the module docstring)."""
        counts = self._counts.used(self._counts.blocks)[:, 0, :]
        used = np.flatnonzero(counts[:, 0] > 0)
        n = int(used[-1]) + 1 if used.size else 0
        return BaseBlockSums(self.base_origin, self.base_len, counts[:n, 0], counts[:n, 1], self._binned.used(n))
