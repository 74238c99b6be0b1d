"""EMG processing: filters, rectification, linear envelope, normalisation, resampling.

Shapes: signals are (n_samples, n_channels), filtered along axis 0 (time first);
rates in Hz, cut-offs in Hz.

Filters
-------
:class:`Butterworth`
    ``order`` is the design order N of one pass, as ``scipy.signal.butter(N, ...)`` and
    MATLAB's ``butter`` take it and as EMG papers quote it (a band-pass of order N
    has N poles per band edge). ``zero_lag=True`` runs it forward then backward
    (``sosfiltfilt``, odd padding of 3 x the filter length): no phase lag, the
    magnitude squared, -6 dB at the cut-off and an effective order 2N.
:class:`CriticallyDamped`
    A cascade of second-order critically damped low-pass passes (Robertson &
    Dowling 2003, J Electromyogr Kinesiol 13:569-573): per pass
    ``y = a0 x + a1 x[-1] + a2 x[-2] + b1 y[-1] + b2 y[-2]`` with
    ``wc = tan(pi f* / fs)``, ``K1 = 2 wc``, ``K2 = wc^2``, ``a0 = K2 / (1 + K1 + K2)``,
    ``a1 = 2 a0``, ``a2 = a0``, ``b1 = 2 a0 (1 / K2 - 1)``, ``b2 = 1 - (a0 + a1 + a2 + b1)``,
    and the cut-off corrected for the number of passes n so that the whole cascade is
    -3 dB at the stated cut-off: ``f* = f_c / C``, ``C = sqrt(2^(1/(2n)) - 1)``.
    ``order`` counts the whole cascade (2 per pass); ``zero_lag=True`` runs half of
    the passes backward. Each pass starts from rest (zero initial state).

Pipelines
---------
:data:`SEED001` (Lencioni et al. 2022, seed 001): 4th-order zero-lag Butterworth
band-pass 20-400 Hz, full-wave rectification, 4th-order zero-lag Butterworth
low-pass 6 Hz. :data:`MOCO_EXAMPLE3DWALKING`: the processing behind
``electromyography.sto`` of opensim-core's Moco example3DWalking (band-pass 50-500 Hz
"6th order", rectification, low-pass 7.5 Hz "4th order", then a critically damped
15 Hz "4th order" filter, peak-normalised). Its README gives only these words; we
found which reading reproduces its file: Butterworth design orders 6 and 4 run
zero-lag, and the critically damped filter as one second-order pass forward and one
backward (cut-off corrected for 2 passes). That gives r > 0.9999 on every channel
(tests/muscle/test_emg.py); other readings (total orders 6 and 4, causal passes)
give 0.62-0.99.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from bonemech.errors import DataError
from bonemech.io.emg import AnalogData

__all__ = [
    "Butterworth", "CriticallyDamped", "EMGPipeline", "SEED001", "MOCO_EXAMPLE3DWALKING", "PIPELINES",
    "process_emg", "normalise", "resample", "critically_damped_coefficients",
]


def _check_cutoff(what: str, fc: float, rate: float) -> float:
    fc = float(fc)
    if not (np.isfinite(fc) and 0 < fc < 0.5 * rate):
        raise DataError(f"{what}: cut-off {fc!r} Hz must lie between 0 and the Nyquist frequency "
                        f"{0.5 * rate:g} Hz of a {rate:g} Hz signal; lower the cut-off or use a faster recording")
    return fc


@dataclass(frozen=True)
class Butterworth:
    """A Butterworth filter (see the module docstring for ``order`` and ``zero_lag``).

    Parameters
    ----------
    kind : {"lowpass", "highpass", "bandpass"}
    cutoff : float or (float, float)
        Hz; a pair for "bandpass".
    order : int
        Design order N of one pass.
    zero_lag : bool
    """

    kind: str
    cutoff: float | tuple[float, float]
    order: int = 4
    zero_lag: bool = True

    def __post_init__(self):
        if self.kind not in ("lowpass", "highpass", "bandpass"):
            raise DataError(f"Butterworth: kind must be 'lowpass', 'highpass' or 'bandpass', found {self.kind!r}")
        if int(self.order) != self.order or self.order < 1:
            raise DataError(f"Butterworth: order must be a positive integer, found {self.order!r}")
        c = self.cutoff
        if self.kind == "bandpass":
            if np.ndim(c) != 1 or len(c) != 2 or not c[0] < c[1]:
                raise DataError(f"Butterworth band-pass: cutoff must be (low, high) with low < high Hz, found {c!r}")
            object.__setattr__(self, "cutoff", (float(c[0]), float(c[1])))
        elif np.ndim(c) != 0:
            raise DataError(f"Butterworth {self.kind}: cutoff must be one frequency in Hz, found {c!r}")

    def sos(self, rate: float) -> np.ndarray:
        """Second-order sections of one pass at ``rate`` Hz."""
        from scipy.signal import butter

        if self.kind == "bandpass":
            wn = [_check_cutoff("Butterworth band-pass", f, rate) for f in self.cutoff]
        else:
            wn = _check_cutoff(f"Butterworth {self.kind}", self.cutoff, rate)
        return butter(int(self.order), wn, btype=self.kind, fs=rate, output="sos")

    def apply(self, x: np.ndarray, rate: float) -> np.ndarray:
        from scipy.signal import sosfilt, sosfiltfilt

        sos = self.sos(rate)
        x = np.asarray(x, dtype=float)
        if self.zero_lag:
            padlen = 3 * (2 * len(sos) + 1)
            if x.shape[0] <= padlen:
                raise DataError(f"Butterworth zero-lag filter needs more than {padlen} samples, found {x.shape[0]}")
            return sosfiltfilt(sos, x, axis=0)
        return sosfilt(sos, x, axis=0)

    def describe(self) -> str:
        c = f"{self.cutoff[0]:g}-{self.cutoff[1]:g}" if self.kind == "bandpass" else f"{self.cutoff:g}"
        return f"Butterworth {self.kind} {c} Hz, order {self.order}{', zero-lag' if self.zero_lag else ''}"


def critically_damped_coefficients(cutoff: float, rate: float, passes: int) -> tuple[np.ndarray, np.ndarray]:
    """``(b, a)`` of one second-order critically damped pass, the cut-off corrected
    for ``passes`` passes (Robertson & Dowling 2003), in scipy's ``lfilter`` form."""
    C = np.sqrt(2.0 ** (1.0 / (2.0 * passes)) - 1.0)
    fstar = _check_cutoff("critically damped filter", cutoff, rate) / C
    if fstar >= 0.5 * rate:
        raise DataError(f"critically damped filter: the corrected cut-off {fstar:g} Hz of {passes} passes exceeds "
                        f"the Nyquist frequency {0.5 * rate:g} Hz; lower the cut-off or the number of passes")
    wc = np.tan(np.pi * fstar / rate)
    K1, K2 = 2.0 * wc, wc * wc
    a0 = K2 / (1.0 + K1 + K2)
    a1, a2 = 2.0 * a0, a0
    b1 = 2.0 * a0 * (1.0 / K2 - 1.0)
    b2 = 1.0 - (a0 + a1 + a2 + b1)
    return np.array([a0, a1, a2]), np.array([1.0, -b1, -b2])


@dataclass(frozen=True)
class CriticallyDamped:
    """A critically damped low-pass cascade (see the module docstring).

    Parameters
    ----------
    cutoff : float
        -3 dB frequency of the whole cascade, Hz.
    order : int
        Even; order / 2 second-order passes.
    zero_lag : bool
        Half of the passes run backward (order must then be a multiple of 4).
    """

    cutoff: float
    order: int = 2
    zero_lag: bool = False

    def __post_init__(self):
        if int(self.order) != self.order or self.order < 2 or self.order % 2:
            raise DataError(f"critically damped filter: order must be an even integer >= 2, found {self.order!r}")
        if self.zero_lag and self.order % 4:
            raise DataError(f"critically damped filter: a zero-lag cascade runs as many passes backward as forward, "
                            f"so its order must be a multiple of 4; found {self.order}")

    @property
    def passes(self) -> int:
        return int(self.order) // 2

    def apply(self, x: np.ndarray, rate: float) -> np.ndarray:
        from scipy.signal import lfilter

        b, a = critically_damped_coefficients(self.cutoff, rate, self.passes)
        y = np.asarray(x, dtype=float)
        fwd = self.passes // 2 if self.zero_lag else self.passes
        for _ in range(fwd):  # each pass is recursive: sequential by nature, vectorised over channels
            y = lfilter(b, a, y, axis=0)
        if self.zero_lag:
            y = y[::-1]
            for _ in range(self.passes - fwd):
                y = lfilter(b, a, y, axis=0)
            y = y[::-1].copy()
        return y

    def describe(self) -> str:
        return f"critically damped low-pass {self.cutoff:g} Hz, order {self.order}{', zero-lag' if self.zero_lag else ''}"


@dataclass(frozen=True)
class EMGPipeline:
    """Raw EMG -> linear envelope.

    Steps, in order: ``prefilters`` (e.g. the band-pass), full-wave rectification
    (if ``rectify``), ``envelope`` filters (e.g. the low-pass), then peak
    normalisation of each channel to 1 (if ``normalise``; see :func:`normalise` for
    normalising to a reference trial instead).
    """

    prefilters: tuple = ()
    rectify: bool = True
    envelope: tuple = ()
    normalise: bool = False
    name: str = "custom"

    def describe(self) -> str:
        parts = [f.describe() for f in self.prefilters]
        if self.rectify:
            parts.append("full-wave rectification")
        parts += [f.describe() for f in self.envelope]
        if self.normalise:
            parts.append("peak-normalised")
        return "; ".join(parts)


SEED001 = EMGPipeline(
    prefilters=(Butterworth("bandpass", (20.0, 400.0), 4, True),),
    envelope=(Butterworth("lowpass", 6.0, 4, True),),
    name="seed001",
)
MOCO_EXAMPLE3DWALKING = EMGPipeline(
    prefilters=(Butterworth("bandpass", (50.0, 500.0), 6, True),),
    envelope=(Butterworth("lowpass", 7.5, 4, True), CriticallyDamped(15.0, 4, True)),
    normalise=True,
    name="moco_example3dwalking",
)
#: named pipelines for study files and the CLI
PIPELINES = {p.name: p for p in (SEED001, MOCO_EXAMPLE3DWALKING)}


def process_emg(analog: AnalogData, pipeline: EMGPipeline | str = SEED001, *,
                channels: Sequence[str] | None = None) -> AnalogData:
    """The linear envelope of EMG channels.

    Parameters
    ----------
    analog : AnalogData
        Raw EMG (e.g. from :func:`bonemech.io.emg.read_analog`).
    pipeline : EMGPipeline or str
        The steps (a name from :data:`PIPELINES` or an :class:`EMGPipeline`).
    channels : sequence of str, optional
        Channels to process (default all).

    Returns
    -------
    AnalogData
        Same time and rate; units "normalised" when the pipeline normalises.
    """
    if isinstance(pipeline, str):
        try:
            pipeline = PIPELINES[pipeline]
        except KeyError:
            raise DataError(f"unknown EMG pipeline {pipeline!r}; expected one of {', '.join(PIPELINES)} or an "
                            f"EMGPipeline") from None
    a = analog.select(channels) if channels is not None else analog
    y = np.array(a.data, dtype=float)
    for f in pipeline.prefilters:
        y = f.apply(y, a.rate)
    if pipeline.rectify:
        y = np.abs(y)
    for f in pipeline.envelope:
        y = f.apply(y, a.rate)
    units = a.units
    if pipeline.normalise:
        y = _peak_normalise(y, a.labels, a.source)
        units = ("normalised",) * len(a.labels)
    return AnalogData(a.time, a.labels, y, a.rate, units, a.source)


def _peak_normalise(y: np.ndarray, labels, src, peak=None) -> np.ndarray:
    pk = np.nanmax(y, axis=0) if peak is None else np.asarray(peak, dtype=float)
    bad = [labels[k] for k in np.flatnonzero(~(pk > 0))]
    if bad:
        raise DataError(f"{src or 'EMG'}: channel(s) {', '.join(bad)} have no positive peak to normalise by (flat "
                        f"or missing signal); check the electrode or leave the channel out")
    return y / pk


def normalise(envelope: AnalogData, reference: AnalogData | None = None) -> AnalogData:
    """Divide each channel by its maximum over this trial, or over ``reference``
    (e.g. a maximal or fastest trial) so that several trials share one scale."""
    if reference is None:
        pk = None
    else:
        missing = [c for c in envelope.labels if c not in reference.labels]
        if missing:
            raise DataError(f"{reference.source or 'reference'}: no channel(s) {', '.join(missing)} to normalise "
                            f"{envelope.source or 'the trial'} by")
        pk = np.nanmax(reference.select(envelope.labels).data, axis=0)
    y = _peak_normalise(envelope.data, envelope.labels, envelope.source, pk)
    return AnalogData(envelope.time, envelope.labels, y, envelope.rate, ("normalised",) * len(envelope.labels),
                      envelope.source)


def resample(envelope: AnalogData, time: np.ndarray) -> np.ndarray:
    """Envelope values at the motion's frame times (F,), by linear interpolation; (F, K).

    Interpolation suits a low-passed envelope (its content lies far below either rate).
    """
    t = np.asarray(time, dtype=float)
    t0, t1 = envelope.time[0], envelope.time[-1]
    eps = 0.5 / envelope.rate
    if t.size and (t.min() < t0 - eps or t.max() > t1 + eps):
        raise DataError(f"{envelope.source or 'EMG'}: the EMG covers {t0:.6g}-{t1:.6g} s but frames from "
                        f"{t.min():.6g} to {t.max():.6g} s were asked for; trim the motion to the EMG's time range")
    tc = np.clip(t, t0, t1)
    return np.stack([np.interp(tc, envelope.time, envelope.data[:, k]) for k in range(envelope.data.shape[1])], axis=1)
