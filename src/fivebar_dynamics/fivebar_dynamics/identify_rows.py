"""The rows that identification fits: the model's terms along the recordings, low-passed at
the signals' band after they are formed (exact, as the model is linear in the parameters, and
it removes the encoder noise the regressor carries), per stretch clear of the singularities."""
from __future__ import annotations

import dataclasses
import math
import re
from dataclasses import dataclass, field

import numpy as np

from .identify_model import MASSES, Layout, hysteresis_states, predict, spring_columns
from .motion_signals import IdentificationError, Signals
from .regressor import chain, link_regressor

KAPPA_MIN = 0.05             # rows closer than this to a type 1 or 2 singularity are left out


@dataclass
class Problem:
    """The recordings as the fit sees them. The model is evaluated on every sample (the
    hysteresis state runs along each whole recording); its terms are then low-passed at the
    signals' band (each stretch of samples clear of the singularities on its own, its ends
    dropped) and taken every `step`-th sample: the fitted rows. mask: a subset of those (the
    jackknife's)."""

    lay: Layout
    s: Signals
    Y: np.ndarray
    bounds: np.ndarray
    runs: list                 # (a, b): stretches of samples clear of the singularities
    sos: np.ndarray | None
    edge: int
    step: int
    total: int
    zi: np.ndarray | None = None            # the filter's unit-step state (sosfilt_zi)
    varying: np.ndarray | None = None       # varying_entries(lay)
    mask: np.ndarray | None = None
    _target: np.ndarray | None = None
    _fixed_J: dict = field(default_factory=dict)  # rows -> the theta-independent Jacobian,
    #                                               filtered once
    _springs: dict = field(default_factory=dict)  # joint -> (its kinematic error, filtered
    #                                               spring_columns): link_side_rows' blocks

    def _filtered(self, x):
        out = []
        for a, b in self.runs:
            y = x[a:b] if self.sos is None else zero_phase(self.sos, self.zi, x[a:b])
            out.append(y[self.edge:b - a - self.edge:self.step])
        return np.concatenate(out)

    def rows(self, x):
        """x (one row per sample) at the fitted rows."""
        return self._masked(self._filtered(x))

    def _masked(self, y):
        return y if self.mask is None else y[self.mask]

    def jacobian_rows(self, J, first: int = 0):
        """A predict Jacobian (or its rows first, first + 1, ...) at every fitted row, the mask
        not applied, filtering only its theta-dependent entries (varying_entries): the rest
        (masses, I_a, friction, and the zeros) is the data's, filtered once. The filter acts on
        each column alone, so this is the filtered J exactly."""
        N, R, P = J.shape
        var = self.varying - first * P
        var = var[(var >= 0) & (var < R * P)]
        if (first, R) not in self._fixed_J:
            fixed = J.reshape(N, R * P).copy()
            fixed[:, var] = 0.0
            self._fixed_J[first, R] = self._filtered(fixed)
        y = self._fixed_J[first, R].copy()
        y[:, var] = self._filtered(J.reshape(N, R * P)[:, var])
        return y.reshape(-1, R, P)

    def evaluate(self, theta, part: str = "all"):
        """(f, J) of predict at the fitted rows; part 'link' or 'motor': of those rows alone
        (f (n, 2), J (n, 2, P)), what each stage needs, at half the filtering."""
        return self.masked(self.evaluate_all_rows(theta, part))

    def evaluate_all_rows(self, theta, part: str = "all"):
        """evaluate() at every fitted row, the mask not applied: one evaluation that the
        subsets share (masked)."""
        f, J = predict(self.lay, self.s, self.Y, theta,
                       hysteresis_states(self.lay, self.s, theta, self.bounds),
                       link_only=part == "link")
        a, b = {"all": (0, 4), "link": (0, 2), "motor": (2, 4)}[part]
        return self._filtered(f[:, a:b]), self.jacobian_rows(J[:, a:b, :], a)

    def link_side_rows(self, theta):
        """The link rows' Jacobian in the link-side parameters alone (masses, curve segments,
        hysteresis levels; every other entry 0) at theta's kinematic error: those entries of
        evaluate(theta, "link"), at about a third of its cost. Each joint's block is kept for
        its kinematic error, so a phase scan, which moves one joint's, forms one block per
        candidate."""
        lay = self.lay
        P = len(lay.names)
        if "masses" not in self._springs:
            im = [lay.index(x) for x in MASSES]
            J = np.zeros((len(self.s), 2, P))
            J[:, :, im] = self.Y
            self._springs["masses"] = self._filtered(J.reshape(len(self.s), -1))
        J = self._springs["masses"].copy().reshape(-1, 2, P)
        for i in range(2):
            ke = [k for k, n in enumerate(lay.names) if n in (f"kinematic_error_cos_{i + 1}",
                                                              f"kinematic_error_sin_{i + 1}")]
            key = np.asarray(theta, dtype=float)[ke].tobytes()
            if self._springs.get(i, (None,))[0] != key:
                idx, cols = spring_columns(lay, self.s, theta, self.bounds, i)
                self._springs[i] = (key, idx, self._filtered(cols))
            _, idx, cols = self._springs[i]
            J[:, i, idx] = cols
        return self._masked(J)

    def masked(self, rows):
        """(f, J) of evaluate_all_rows at this problem's rows."""
        return tuple(self._masked(x) for x in rows)

    @property
    def target(self):
        if self._target is None:
            tgt = np.zeros((len(self.s), 4))
            tgt[:, 2:4] = self.s.tau
            self._target = self.rows(tgt)
        return self._target

    @property
    def t(self):
        return self.rows(self.s.t)

    def subset(self, keep) -> "Problem":
        """The same problem on the fitted rows where keep is True."""
        full = np.ones(len(self.t), dtype=bool) if self.mask is None else self.mask.copy()
        full[np.flatnonzero(full)] = keep
        return dataclasses.replace(self, mask=full, _target=None)


def zero_phase(sos, zi, x):
    """scipy.signal.sosfiltfilt(sos, x, axis=0) (odd extension by 3 (2 sections + 1) samples,
    forward and backward from the steady state zi of each end), with zi computed once: the fit
    filters hundreds of times (with numba, its own loop: 2.5x faster than scipy's on the
    fit's short columns)."""
    n = 3 * (2 * len(sos) + 1)
    x = np.asarray(x, dtype=float)
    if len(x) <= n:
        raise ValueError(f"{len(x)} samples are too few for the {n}-sample padding")
    ext = np.concatenate([2 * x[0] - x[n:0:-1], x, 2 * x[-1] - x[-2:-(n + 2):-1]])
    if _sos_columns is None:
        from scipy.signal import sosfilt
        z = zi.reshape((len(sos), 2) + (1,) * (x.ndim - 1))
        y, _ = sosfilt(sos, ext, axis=0, zi=z * ext[0])
        y, _ = sosfilt(sos, y[::-1], axis=0, zi=z * y[-1])
        return y[::-1][n:-n]
    cols = np.ascontiguousarray(ext.reshape(len(ext), -1))
    y = _sos_columns(sos, cols, zi, True)
    y = _sos_columns(sos, y, zi, False)
    return y[n:-n].reshape(x.shape)


def _sos_pass(sos, x, zi, forward):
    """One pass of the second-order sections (transposed direct form II, as scipy's sosfilt)
    down (forward) or up the rows of x (n, m), each column from the steady state zi times its
    first sample in that direction."""
    n, m = x.shape
    y = np.empty_like(x)
    z = np.empty((sos.shape[0], 2, m))
    first = 0 if forward else n - 1
    for k in range(sos.shape[0]):
        for c in range(m):
            z[k, 0, c] = zi[k, 0] * x[first, c]
            z[k, 1, c] = zi[k, 1] * x[first, c]
    for i in range(n):
        t = i if forward else n - 1 - i
        for c in range(m):
            v = x[t, c]
            for k in range(sos.shape[0]):
                out = sos[k, 0] * v + z[k, 0, c]
                z[k, 0, c] = sos[k, 1] * v - sos[k, 4] * out + z[k, 1, c]
                z[k, 1, c] = sos[k, 2] * v - sos[k, 5] * out
                v = out
            y[t, c] = v
    return y


try:
    from numba import njit
    _sos_columns = njit(cache=True)(_sos_pass)
except ImportError:  # pragma: no cover - numba is in requirements; scipy's sosfilt then
    _sos_columns = None


def varying_entries(lay: Layout) -> np.ndarray:
    """Flat indices (row * P + parameter) of the predict Jacobian's entries that depend on theta:
    joint j's curve segments, hysteresis level and kinematic error, in its link and motor rows
    (through the deflection and its hysteresis state)."""
    P = len(lay.names)
    out = []
    for k, name in enumerate(lay.names):
        m = re.match(r"(stiffness|hysteresis_torque|kinematic_error_cos|kinematic_error_sin)_"
                     r"(\d)", name)
        if m:
            j = int(m.group(2))
            out += [(j - 1) * P + k, (j + 1) * P + k]
    return np.array(sorted(out), dtype=int)


def problem(lay: Layout, parts) -> Problem:
    """The fit's rows from recordings `parts`: samples within KAPPA_MIN of a type 1 or 2
    singularity are left out (the regressor divides by kappa_2) and split the recording."""
    from scipy.signal import butter, sosfilt_zi
    s = Signals.concat(parts)
    ch = chain(lay.p, s)
    ok = (np.abs(ch.kappa2) > KAPPA_MIN) & (ch.kappa1 > KAPPA_MIN)
    Y = link_regressor(ch)
    Y[~ok] = 0.0
    bounds = np.cumsum([0] + [len(x) for x in parts])
    band, h = s.band, s.period
    if band is None:
        sos, edge, step = None, 0, 1
    else:
        sos = butter(4, band, fs=1.0 / h, output="sos")
        edge = int(math.ceil(3.0 / band / h))
        step = max(1, int(1.0 / (10.0 * band * h)))
    runs = []
    for a0, b0 in zip(bounds[:-1], bounds[1:]):
        edges = np.flatnonzero(np.diff(np.r_[0, ok[a0:b0].astype(int), 0]))
        for a, b in zip(edges[0::2], edges[1::2]):
            if b - a > 2 * edge + 8:
                runs.append((a0 + a, a0 + b))
    if not runs:
        raise IdentificationError(
            f"no stretch of samples clear of kappa {KAPPA_MIN} of a type 1 or type 2 singularity"
            + (f" and longer than {2 * edge * h:.3g} s (the {band:g} Hz band's ends)"
               if band else "") + ": no row to identify from")
    return Problem(lay=lay, s=s, Y=Y, bounds=bounds, runs=runs, sos=sos, edge=edge,
                   step=step, total=len(s), zi=None if sos is None else sosfilt_zi(sos),
                   varying=varying_entries(lay))
