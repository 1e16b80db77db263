"""Spectral and parametric estimates of damped sinusoids (paper Section 4).

The numerical stages of :mod:`crane_env.sysid.estimators`, on plain arrays:

1. :func:`fft_peaks` -- the paper's route: FFT of a windowed (Hann), zero-padded
   record and peak picking with parabolic interpolation of the log magnitude
   between bins. Frequencies only; resolution limited by the record length.
2. :func:`matrix_pencil` -- parametric poles ``s_k = -zeta_k w_k + i w_k
   sqrt(1 - zeta_k^2)`` of a sum of damped sinusoids (Hua & Sarkar's matrix
   pencil, multi-channel: stacked Hankel matrices sharing the poles), with the
   model order chosen by the Bayesian information criterion (:func:`select_order`).
3. :func:`fit_damped_sinusoids` -- nonlinear least squares refinement of the
   poles on all samples (uneven times allowed, so gaps are simply absent
   samples), with amplitudes solved linearly (variable projection). The
   **uncertainty** of every estimate is the least-squares covariance at the
   solution, ``cov = s^2 (J^T J)^-1`` with the full Jacobian ``J`` over poles,
   amplitudes and offsets and ``s^2 = RSS / (N - p)`` (the Cramer-Rao bound of
   white Gaussian noise, evaluated at the estimate), optionally the Newey-West
   (HAC) sandwich for coloured residuals; it is propagated to natural
   frequency and damping ratio with the delta method. Standard errors, 1 sigma.

The model of each channel ``c`` is

.. math::

    y_c(t) = d_c + \\sum_k e^{-\\sigma_k t}
             (a_{kc} \\cos \\omega_k t + b_{kc} \\sin \\omega_k t)

with ``omega_n = sqrt(sigma^2 + omega^2)`` and ``zeta = sigma / omega_n``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from scipy.linalg import block_diag, cho_factor, cho_solve
from scipy.optimize import least_squares
from scipy.signal import find_peaks


# ====================================================================== FFT
def fft_spectrum(x: np.ndarray, fs: float, window: str = "hann", pad: int = 8
                 ) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """One-sided amplitude spectrum of a (mean-removed) record.

    Parameters
    ----------
    x
        Samples (n,), uniformly spaced.
    fs
        Sample rate [Hz].
    window
        ``"hann"`` or ``"rect"``.
    pad
        Zero padding: the FFT length is the next power of two >= ``pad * n``.

    Returns
    -------
    f, amplitude
        Frequencies [Hz] and amplitude (window-gain corrected: a sinusoid of
        amplitude A on a bin gives A).
    """
    x = np.asarray(x, dtype=float)
    x = x - x.mean()
    n = len(x)
    w = np.hanning(n) if window == "hann" else np.ones(n)
    nfft = 1 << int(math.ceil(math.log2(max(2, pad * n))))
    X = np.fft.rfft(x * w, nfft)
    return np.fft.rfftfreq(nfft, 1.0 / fs), 2.0 * np.abs(X) / w.sum()


def fft_peaks(x: np.ndarray, fs: float, n_peaks: int | None = None, fmin: float = 0.0,
              fmax: float | None = None, window: str = "hann", pad: int = 8,
              rel_height: float = 0.05) -> list[tuple[float, float]]:  # fmt: skip
    """Peaks of the spectrum, the paper's FFT frequency identification.

    Each local maximum above ``rel_height`` x the largest in ``[fmin, fmax]``
    is refined by a parabola through the log magnitude of the bin and its two
    neighbours (exact for a Gaussian peak; a bias of a few 1e-3 of the
    original bin width 1/T for a Hann-windowed sinusoid with 8x zero padding).

    Returns
    -------
    list of (frequency [Hz], amplitude)
        Strongest first, at most ``n_peaks``.
    """
    f, a = fft_spectrum(x, fs, window, pad)
    fmax = fs / 2 if fmax is None else fmax
    band = (f >= fmin) & (f <= fmax)
    if not band.any():
        return []
    top = a[band].max()
    idx, _ = find_peaks(a, height=rel_height * top)
    out = []
    for i in idx:
        if not band[i] or i == 0 or i == len(a) - 1:
            continue
        la, lb, lc = np.log(a[i - 1 : i + 2] + 1e-300)
        den = la - 2 * lb + lc
        delta = 0.5 * (la - lc) / den if den < 0 else 0.0
        df = f[1] - f[0]
        out.append((float(f[i] + delta * df), float(np.exp(lb - 0.25 * (la - lc) * delta))))
    out.sort(key=lambda p: -p[1])
    return out[:n_peaks] if n_peaks is not None else out


# ============================================================ matrix pencil
def matrix_pencil(y: np.ndarray, dt: float, order: int, pencil: int | None = None) -> np.ndarray:
    """Continuous-time poles of a sum of damped exponentials by the matrix pencil.

    Parameters
    ----------
    y
        Uniform samples (n,) or (n, m) (m channels sharing the poles).
    dt
        Sample period [s].
    order
        Number of poles M (2 per real oscillatory mode).
    pencil
        Pencil parameter L (default ``min(n // 3, 250)``).

    Returns
    -------
    numpy.ndarray
        M complex poles ``s = ln(z) / dt`` [1/s].
    """
    return _pencil_poles(_pencil_basis(y, order, pencil), order, dt)


def _pencil_basis(y: np.ndarray, order: int, pencil: int | None = None) -> np.ndarray:
    """Right singular vectors (L+1, L+1) of the (block) Hankel matrix, strongest first."""
    Y = np.asarray(y, dtype=float)
    if Y.ndim == 1:
        Y = Y[:, None]
    n, m = Y.shape
    L = min(n // 3, 250) if pencil is None else int(pencil)
    if not order < L < n - order:
        raise ValueError(f"pencil parameter {L} must lie between order {order} and n - order")
    # Right singular vectors = eigenvectors of the Gram matrix H^T H (much cheaper than the
    # SVD of the tall H; the squared condition number is harmless for the dominant subspace).
    # H has the rows Y[r : r + L + 1, c], r < N = n - L, so (H^T H)[i, i + d] is the sum over
    # s = i .. i + N - 1 of the lag products c[s, d] = Y[s] . Y[s + d]: one sum, then updates.
    N = n - L
    c = np.einsum("sc,scd->sd", Y, sliding_window_view(np.vstack([Y, np.zeros((L, m))]), L + 1,
                                                      axis=0))  # fmt: skip
    D = c[:N].sum(axis=0) + np.vstack([np.zeros(L + 1), np.cumsum(c[N:n] - c[:L], axis=0)])
    i, j = np.triu_indices(L + 1)
    G = np.empty((L + 1, L + 1))
    G[i, j] = G[j, i] = D[i, j - i]
    w, V = np.linalg.eigh(G)
    return V[:, np.argsort(w)[::-1]]


def _pencil_poles(V: np.ndarray, order: int, dt: float) -> np.ndarray:
    """Poles from the ``order`` dominant right singular vectors (shift invariance)."""
    Vm = V[:, :order]
    V1, V2 = Vm[:-1], Vm[1:]
    z = np.linalg.eigvals(np.linalg.lstsq(V1, V2, rcond=None)[0])
    z = z[np.abs(z) > 1e-12]
    return np.log(z.astype(complex)) / dt


def _oscillatory(s: np.ndarray, fmin: float, fmax: float, zeta_max: float) -> np.ndarray:
    """Upper-half-plane poles in the band and below the damping limit, sorted by frequency."""
    s = s[s.imag > 0]
    wn = np.abs(s)
    zeta = -s.real / np.maximum(wn, 1e-300)
    keep = (wn >= 2 * np.pi * fmin) & (wn <= 2 * np.pi * fmax) & (zeta < zeta_max) & (zeta > -0.02)
    s = s[keep]
    return s[np.argsort(np.abs(s))]


#: Largest exponent -sigma t in the design matrix [-]: a trial step that makes a pole grow
#: fast gets a finite, huge residual and is rejected (no fitted mode comes near the cap).
GROWTH_CAP = 50.0


def _basis(t: np.ndarray, sig: np.ndarray, om: np.ndarray, offset: bool) -> np.ndarray:
    """Design matrix (n, 2K [+1]) of the damped cos/sin pairs [and the offset]."""
    K = len(sig)
    e = np.exp(np.minimum(-np.outer(t, sig), GROWTH_CAP))
    ph = np.outer(t, om)
    B = np.empty((len(t), 2 * K + int(offset)))
    np.multiply(e, np.cos(ph), out=B[:, 0 : 2 * K : 2])
    np.multiply(e, np.sin(ph), out=B[:, 1 : 2 * K : 2])
    if offset:
        B[:, -1] = 1.0
    return B


class VariableProjection:
    """Variable projection at one pole set: amplitudes, residual, and its Jacobian.

    For ``r = Y - B(theta) B^+ Y`` (all channels, column-major) the Jacobian over
    ``theta = [sigma_1, omega_1, ...]`` is Golub and Pereyra's
    ``dr/dtheta_j = -P_perp (dB/dtheta_j) c - (B^+)^T (dB/dtheta_j)^T r``, with
    ``P_perp = I - B B^+`` and ``c`` the amplitudes. Each theta_j moves one cos/sin
    pair, so ``dB/dtheta_j`` is two columns of ``t B``. ``B^+`` comes from the
    normal equations of the column-scaled basis (Cholesky), or from its SVD when
    those are ill-conditioned (as :func:`numpy.linalg.lstsq` would).
    """

    def __init__(self, t: np.ndarray, Y: np.ndarray, theta: np.ndarray, offset: bool) -> None:
        self.theta = np.array(theta, dtype=float)
        self.t = t
        self.B = B = _basis(t, self.theta[0::2], self.theta[1::2], offset)
        self.d = d = 1.0 / np.maximum(np.sqrt(np.einsum("ij,ij->j", B, B)), 1e-300)
        self.Bs = Bs = B * d
        G = Bs.T @ Bs
        try:
            c, low = cho_factor(G, check_finite=False)
            if np.min(np.abs(np.diag(c))) ** 2 < 1e-10 * np.max(np.abs(np.diag(c))) ** 2:
                raise np.linalg.LinAlgError
            self.cho, self.svd = (c, low), None
            coef = cho_solve(self.cho, Bs.T @ Y, check_finite=False) * d[:, None]
        except np.linalg.LinAlgError:
            U, S, Vt = np.linalg.svd(Bs, full_matrices=False)
            k = S > S[0] * np.finfo(float).eps * max(Bs.shape)
            self.cho, self.svd = None, (U[:, k], S[k], Vt[k])
            coef = np.linalg.lstsq(B, Y, rcond=None)[0]
        self.coef = coef
        self.r = Y - B @ coef
        self._reduced: tuple[np.ndarray, np.ndarray] | None = None

    def _tb(self) -> tuple[np.ndarray, np.ndarray]:
        """``t B`` (n, 2K) and blocks (2K, m, 2K): d(model_c)/d(theta) = (t B) blocks[:, c]."""
        K = len(self.theta) // 2
        m = self.coef.shape[1]
        a, b = self.coef[0 : 2 * K : 2], self.coef[1 : 2 * K : 2]  # (K, m)
        blocks = np.zeros((2 * K, m, 2 * K))
        k = np.arange(K)
        # d/dsigma_k = -(a t e cos + b t e sin); d/domega_k = b t e cos - a t e sin
        blocks[2 * k, :, 2 * k], blocks[2 * k + 1, :, 2 * k] = -a, -b
        blocks[2 * k, :, 2 * k + 1], blocks[2 * k + 1, :, 2 * k + 1] = b, -a
        return self.t[:, None] * self.B[:, : 2 * K], blocks

    def model_derivatives(self) -> np.ndarray:
        """(m n, 2K): d(model)/d(theta) at fixed amplitudes, rows channel by channel."""
        tB, blocks = self._tb()
        out = np.matmul(tB, blocks.transpose(1, 0, 2))  # (m, n, 2K)
        return out.reshape(-1, blocks.shape[0])

    def factors(self) -> tuple[np.ndarray, np.ndarray]:
        """``A`` (n, p) and ``X`` (m, p, 2K): the Jacobian of channel c is ``A X[c]``."""
        tB, blocks = self._tb()
        K2, m = blocks.shape[0], blocks.shape[1]
        S = tB.T @ self.r  # (2K, m): [t e cos . r, t e sin . r] per pole
        V = np.zeros((self.B.shape[1], m, K2))  # (dB/dtheta)^T r, channel by channel
        k = np.arange(K2 // 2)
        V[2 * k, :, 2 * k], V[2 * k + 1, :, 2 * k] = -S[0::2], -S[1::2]
        V[2 * k, :, 2 * k + 1], V[2 * k + 1, :, 2 * k + 1] = -S[1::2], S[0::2]
        V = V.reshape(-1, m * K2) * self.d[:, None]
        flat = blocks.reshape(K2, m * K2)
        if self.cho is not None:  # P_perp U = U - Bs G^-1 Bs^T U, (B^+)^T v = Bs G^-1 (d v)
            A = self.Bs
            W = cho_solve(self.cho, (A.T @ tB) @ flat - V, check_finite=False)
        else:  # the same with Bs = Q diag(sv) Vt
            A, sv, Vt = self.svd
            W = (A.T @ tB) @ flat - (Vt @ V) / sv[:, None]
        # J_c = A W_c - (t B) blocks_c = [A, t B] [W_c; -blocks_c]
        X = np.concatenate([W.reshape(-1, m, K2), -blocks]).transpose(1, 0, 2)
        return np.hstack([A, tB]), X

    def jacobian(self) -> np.ndarray:
        """(m n, 2K) Jacobian of the residual vector ``r.ravel(order="F")``."""
        A, X = self.factors()
        return np.matmul(A, X).reshape(-1, X.shape[2])

    def reduced(self) -> tuple[np.ndarray, np.ndarray]:
        """Residual and Jacobian on ``m (p + 1)`` rows with the ``|r|``, ``J^T r`` and
        ``J^T J`` of the full ones, so Levenberg-Marquardt takes the same steps.

        With ``[A, r] = Q [[R, g], [0, T]]`` (QR, r: one column per channel) the rows of
        channel c are ``[g_c; |T_c|]`` and ``[R X_c; 0]``.
        """
        if self._reduced is None:
            A, X = self.factors()
            p, m, K2 = A.shape[1], X.shape[0], X.shape[2]
            R = np.zeros((p + m, p + m))  # zero rows where there are fewer samples
            R[: min(len(A), p + m)] = np.linalg.qr(np.hstack([A, self.r]), mode="r")
            f = np.vstack([R[:p, p:], np.linalg.norm(R[p:, p:], axis=0)]).T.ravel()
            J = np.concatenate([np.matmul(R[:p, :p], X), np.zeros((m, 1, K2))], axis=1)
            self._reduced = f, J.reshape(-1, K2)
        return self._reduced


def select_order(
    t: np.ndarray,
    Y: np.ndarray,
    max_modes: int = 8,
    fmin: float = 0.0,
    fmax: float | None = None,
    zeta_max: float = 0.3,
    offset: bool = True,
    segment: slice | None = None,
) -> tuple[np.ndarray, dict]:
    """Pencil poles at the model order with the least BIC.

    For each even pencil order ``M = 2, 4, ..., 2 max_modes`` (plus two spare
    poles for drift and noise), the oscillatory poles in the band are kept, the
    amplitudes are fitted linearly on all samples, and
    ``BIC = N ln(RSS / N) + p ln N`` with ``p`` the number of real parameters
    (2 per pole pair, 2 amplitudes per pair and channel, an offset per channel).

    Parameters
    ----------
    t, Y
        Times (n,) [s] (may have gaps) and samples (n, m), already weighted.
    segment
        Gap-free, uniformly sampled slice for the pencil (default: all).

    Returns
    -------
    poles, info
        Oscillatory poles (K,) and ``{"order": K, "bic": {K: value}}``.
    """
    seg = slice(0, len(t)) if segment is None else segment
    ts = t[seg]
    dt = float(np.median(np.diff(ts)))
    fmax = 0.5 / dt if fmax is None else fmax
    n_all, m = Y.size, Y.shape[1]
    Yc = Y - Y.mean(axis=0) if offset else Y
    rss0 = float(np.sum(Yc**2))
    best = (n_all * math.log(rss0 / n_all + 1e-300) + m * math.log(n_all), np.zeros(0, complex))
    bic: dict[int, float] = {0: best[0]}
    L = min(len(ts) // 3, 250)
    if not 2 * max_modes + 2 < L < len(ts) - 2 * max_modes - 2:
        raise ValueError(
            f"{len(ts)} uniform samples are too few for {max_modes} modes "
            f"(need more than {6 * max_modes + 6})"
        )
    V = _pencil_basis(Y[seg], 2 * max_modes + 2, L)
    for K in range(1, max_modes + 1):
        M = 2 * K + 2
        s = _oscillatory(_pencil_poles(V, M, dt), fmin, fmax, zeta_max)
        if len(s) == 0:
            continue
        s = s[np.argsort(np.abs(s))]
        theta = np.column_stack([-s.real, s.imag]).ravel()
        rss = float(np.sum(VariableProjection(t - t[0], Y, theta, offset).r ** 2))
        p = 2 * len(s) + 2 * len(s) * m + (m if offset else 0)
        b = n_all * math.log(rss / n_all + 1e-300) + p * math.log(n_all)
        bic[len(s)] = min(b, bic.get(len(s), np.inf))
        if b < best[0]:
            best = (b, s)
    return best[1], {"order": len(best[1]), "bic": bic}


# ====================================================== nonlinear refinement
@dataclass(frozen=True)
class ModeEstimate:
    """One identified mode. SI units; ``*_std`` are standard errors (1 sigma).

    ``amplitude`` is the initial amplitude in the channel where the mode is
    strongest relative to that channel's noise (``channel``); ``amplitudes``
    holds one per fitted channel (in the channels' units).
    """

    frequency: float  # natural frequency f_n = |s| / (2 pi) [Hz]
    damping: float  # damping ratio zeta [-]
    amplitude: float  # initial amplitude in ``channel`` [channel unit]
    frequency_std: float  # [Hz]
    damping_std: float  # [-]
    amplitude_std: float  # [channel unit]
    channel: str = ""
    amplitudes: tuple[float, ...] = ()
    channels: tuple[str, ...] = ()
    snr: float = math.inf  # amplitude / amplitude_std in ``channel``
    direction: str = ""
    method: str = "pencil+nls"

    @property
    def damped_frequency(self) -> float:
        """Damped frequency f_d = f_n sqrt(1 - zeta^2) [Hz]."""
        return self.frequency * math.sqrt(max(0.0, 1.0 - self.damping**2))

    def ci95(self, name: str = "frequency") -> tuple[float, float]:
        """Normal 95 % interval of ``frequency`` or ``damping``."""
        v, s = getattr(self, name), getattr(self, f"{name}_std")
        return (v - 1.959964 * s, v + 1.959964 * s)

    def to_dict(self) -> dict:
        """JSON-ready dict (floats, lists)."""
        return {
            "frequency_hz": self.frequency,
            "frequency_std": self.frequency_std,
            "damping": self.damping,
            "damping_std": self.damping_std,
            "amplitude": self.amplitude,
            "amplitude_std": self.amplitude_std,
            "channel": self.channel,
            "snr": self.snr,
            "direction": self.direction,
            "method": self.method,
        }


@dataclass
class SinusoidFit:
    """Result of :func:`fit_damped_sinusoids`."""

    modes: list[ModeEstimate]
    sigma: np.ndarray  # (K,) decay rates [1/s]
    omega: np.ndarray  # (K,) damped angular frequencies [rad/s]
    coef: np.ndarray  # (2K [+1], m) amplitudes (a, b pairs) and offsets
    cov: np.ndarray  # covariance of [sigma_1, omega_1, ..., coef.ravel(order="F")]
    residual: np.ndarray  # (n, m) in the input units
    noise_std: np.ndarray  # (m,) residual standard deviation per channel
    t0: float  # time origin of the amplitudes [s]
    success: bool = True
    info: dict = field(default_factory=dict)


def _hac(J: np.ndarray, r: np.ndarray, n: int, m: int, lags: int) -> np.ndarray:
    """Newey-West estimate of J^T Omega J for residuals correlated in time (per channel)."""
    p = J.shape[1]
    G = (J * r[:, None]).reshape(m, n, p)  # rows channel-major
    S = np.einsum("cti,ctj->ij", G, G)
    for lag in range(1, lags + 1):
        w = 1.0 - lag / (lags + 1.0)
        C = np.einsum("cti,ctj->ij", G[:, lag:], G[:, :-lag])
        S += w * (C + C.T)
    return S


def fit_damped_sinusoids(
    t: np.ndarray,
    y: np.ndarray,
    poles: np.ndarray,
    channels: Sequence[str] | None = None,
    offset: bool = True,
    covariance: str = "ls",
    weights: np.ndarray | None = None,
    hac_lags: int | None = None,
    jacobian: str = "analytic",
) -> SinusoidFit:
    """Nonlinear least squares refinement of damped sinusoids with uncertainties.

    Parameters
    ----------
    t
        Sample times (n,) [s]; need not be uniform (gaps are absent samples).
    y
        Samples (n,) or (n, m); the channels share the poles.
    poles
        Initial poles (K,) ``s = -sigma + i omega`` [1/s] (upper half plane).
    channels
        Channel names for the estimates (default ``ch0, ch1, ...``).
    offset
        Fit a constant per channel.
    covariance
        ``"ls"``: ``s^2 (J^T J)^-1`` (white noise); ``"hac"``: Newey-West
        sandwich, robust to residual correlation over ``hac_lags`` samples.
    weights
        Per-channel weights (m,) (default: 1 / residual std of a first pass,
        so each channel counts by its own noise level).
    jacobian
        Jacobian of the variable-projection residual for the Levenberg-Marquardt
        iteration: ``"analytic"`` (:class:`VariableProjection`) or ``"2-point"``
        (forward differences, 2K residual evaluations per iteration: a slower
        cross-check that converges to the same minimum).

    Returns
    -------
    SinusoidFit
    """
    if jacobian not in ("analytic", "2-point"):
        raise ValueError(f"jacobian must be 'analytic' or '2-point', got {jacobian!r}")
    t = np.asarray(t, dtype=float)
    Y = np.asarray(y, dtype=float)
    if Y.ndim == 1:
        Y = Y[:, None]
    n, m = Y.shape
    names = tuple(channels) if channels is not None else tuple(f"ch{i}" for i in range(m))
    t0 = float(t[0])
    tt = t - t0
    poles = np.asarray(poles, dtype=complex)
    K = len(poles)
    if K == 0:
        coef = Y.mean(axis=0, keepdims=True) if offset else np.zeros((0, m))
        res = Y - (coef if offset else 0.0)
        return SinusoidFit([], np.zeros(0), np.zeros(0), coef, np.zeros((0, 0)), res,
                           res.std(axis=0), t0)  # fmt: skip
    passes = 2 if weights is None else 1
    w = 1.0 / np.maximum(Y.std(axis=0), 1e-300) if weights is None else np.asarray(weights, float)
    theta = np.column_stack([-poles.real, poles.imag]).ravel()
    success = True
    for _ in range(passes):
        Yw = Y * w
        last: list[VariableProjection] = []

        def at(th: np.ndarray, Yw: np.ndarray = Yw, last: list = last) -> VariableProjection:
            if not (last and np.array_equal(last[0].theta, th)):
                last[:] = [VariableProjection(tt, Yw, th, offset)]
            return last[0]

        if jacobian == "analytic":
            fun, jac = (lambda th: at(th).reduced()[0]), (lambda th: at(th).reduced()[1])
        else:
            fun, jac = (lambda th: at(th).r.ravel(order="F")), jacobian
        sol = least_squares(fun, theta, jac=jac, x_scale="jac", method="lm", xtol=1e-12,
                            ftol=1e-12, gtol=1e-12, max_nfev=400)  # fmt: skip
        success = success and sol.status > 0
        theta = sol.x.copy()
        theta[1::2] = np.abs(theta[1::2])  # cos/sin pair: the sign of omega is arbitrary
        if weights is None:
            r = VariableProjection(tt, Y, theta, offset).r
            w = 1.0 / np.maximum(r.std(axis=0), 1e-300)
    sig, om = theta[0::2], theta[1::2]
    pr = VariableProjection(tt, Y * w, theta, offset)
    coef_w, rw = pr.coef, pr.r
    # Full Jacobian of the weighted model over [sigma, omega pairs, coef (column-major)].
    nb = pr.B.shape[1]
    p = 2 * K + nb * m
    J = np.hstack([pr.model_derivatives(), block_diag(*[pr.B] * m)])
    rv = rw.ravel(order="F")
    dof = max(1, n * m - p)
    JtJ = J.T @ J
    try:
        inv = np.linalg.inv(JtJ)
    except np.linalg.LinAlgError:
        inv = np.linalg.pinv(JtJ)
    if covariance == "hac":
        lags = hac_lags if hac_lags is not None else int(4 * (n / 100.0) ** (2.0 / 9.0))
        cov = inv @ _hac(J, rv, n, m, lags) @ inv * (n * m / dof)
    elif covariance == "ls":
        cov = inv * float(rv @ rv) / dof
    else:
        raise ValueError(f"covariance must be 'ls' or 'hac', got {covariance!r}")
    noise = rw.std(axis=0) / w
    modes = []
    for k in range(K):
        wn = math.hypot(sig[k], om[k])
        zeta = sig[k] / wn
        g_w = np.array([sig[k] / wn, om[k] / wn])
        g_z = np.array([om[k] ** 2 / wn**3, -sig[k] * om[k] / wn**3])
        C2 = cov[2 * k : 2 * k + 2, 2 * k : 2 * k + 2]
        f_std = math.sqrt(max(g_w @ C2 @ g_w, 0.0)) / (2 * np.pi)
        z_std = math.sqrt(max(g_z @ C2 @ g_z, 0.0))
        amps, amp_std = [], []
        for ch in range(m):
            ia = 2 * K + ch * nb + 2 * k
            a, b = coef_w[2 * k, ch], coef_w[2 * k + 1, ch]
            A = math.hypot(a, b)
            g = np.array([a, b]) / max(A, 1e-300)
            Ca = cov[ia : ia + 2, ia : ia + 2]
            amps.append(A / w[ch])
            amp_std.append(math.sqrt(max(g @ Ca @ g, 0.0)) / w[ch])
        snr = np.array(amps) / np.maximum(np.array(amp_std), 1e-300)
        best = int(np.argmax(snr))
        modes.append(
            ModeEstimate(
                frequency=wn / (2 * np.pi),
                damping=float(zeta),
                amplitude=float(amps[best]),
                frequency_std=f_std,
                damping_std=z_std,
                amplitude_std=float(amp_std[best]),
                channel=names[best],
                amplitudes=tuple(float(a) for a in amps),
                channels=names,
                snr=float(snr[best]),
            )
        )
    coef = coef_w / w
    return SinusoidFit(modes, sig, om, coef, cov, rw / w, noise, t0, success)


# ================================================================ pipeline
def estimate_modes(
    t: np.ndarray,
    y: np.ndarray,
    channels: Sequence[str] | None = None,
    fmin: float = 0.0,
    fmax: float | None = None,
    max_modes: int = 8,
    zeta_max: float = 0.3,
    min_snr: float = 5.0,
    covariance: str = "ls",
    segment: slice | None = None,
    detrend: str = "constant",
) -> list[ModeEstimate]:
    """Modes of a free-vibration record: FFT check, pencil + BIC order, NLS refinement.

    Parameters
    ----------
    t
        Times (n,) [s], increasing; may have gaps (then ``segment`` should name
        the longest uniform piece, used for the pencil; the NLS uses all samples).
    y
        Samples (n,) or (n, m).
    channels
        Names of the columns of ``y``.
    fmin, fmax
        Band of the reported modes [Hz] (default: up to the Nyquist frequency).
        Modes outside it are still fitted (they would bias the others) but not returned.
    max_modes
        Largest number of oscillatory modes tried by the order selection.
    zeta_max
        Poles with a larger damping ratio are treated as noise/drift, not modes.
    min_snr
        Drop estimates whose amplitude is below ``min_snr`` standard errors.
    covariance
        See :func:`fit_damped_sinusoids`.
    detrend
        ``"constant"`` (an offset per channel is fitted) or ``"linear"`` (a
        straight line per channel is removed first, e.g. a drifting bias).

    Returns
    -------
    list of ModeEstimate
        Sorted by frequency.
    """
    t = np.asarray(t, dtype=float)
    Y = np.asarray(y, dtype=float)
    if Y.ndim == 1:
        Y = Y[:, None]
    if detrend == "linear":
        A = np.column_stack([np.ones_like(t), t - t[0]])
        Y = Y - A @ np.linalg.lstsq(A, Y, rcond=None)[0]
    elif detrend != "constant":
        raise ValueError(f"detrend must be 'constant' or 'linear', got {detrend!r}")
    scale = np.maximum(Y.std(axis=0), 1e-300)
    seg = slice(0, len(t)) if segment is None else segment
    dt = float(np.median(np.diff(t[seg])))
    nyq = 0.5 / dt
    poles, info = select_order(t, Y / scale, max_modes, 0.0, nyq * 0.98, zeta_max, True, seg)
    fit = fit_damped_sinusoids(t, Y, poles, channels, True, covariance)
    fmax = nyq if fmax is None else fmax
    out = []
    for mode in fit.modes:
        if not (fmin <= mode.frequency <= fmax) or mode.damping >= zeta_max:
            continue
        if mode.snr < min_snr:
            continue
        out.append(mode)
    return sorted(out, key=lambda e: e.frequency)


__all__ = [
    "ModeEstimate", "SinusoidFit", "fft_spectrum", "fft_peaks", "matrix_pencil",
    "select_order", "fit_damped_sinusoids", "estimate_modes",
]  # fmt: skip
