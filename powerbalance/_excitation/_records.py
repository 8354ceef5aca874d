"""Recorded ground motions: the readers, and what the power balance takes from a record.

A :class:`Record` is a uniformly sampled base acceleration in m/s². The direct simulator drives
every base with the record itself, delayed by the wave's travel time. The power balance cannot
take a single time history; it takes the record as a uniformly modulated process (``docs/model.md``
§ 12.5): an envelope e(t) fitted to the record's cumulative Arias intensity and a stationary
spectrum G(f), the record's Welch estimate scaled so that the process has the record's energy,
E∫a² dt = ∫e² dt · ∫G df = ∫a_rec² dt.
"""

from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path

import numpy as np

from ._envelopes import RiseHoldDecay
from ._spectra import TableSpectrum

__all__ = ["Record", "read_at2", "read_two_column", "read_record", "UNITS", "GRAVITY", "record_excitation", "arias_intensity"]

GRAVITY = 9.80665  # m/s², standard gravity (the g of the records)

# unit name -> factor to m/s²
UNITS = {"g": GRAVITY, "m/s2": 1.0, "m/s^2": 1.0, "cm/s2": 0.01, "cm/s^2": 0.01, "gal": 0.01, "mm/s2": 1e-3, "mm/s^2": 1e-3}


@dataclasses.dataclass(frozen=True, eq=False)
class Record:
    """A base acceleration sampled every ``time_step`` (s) from t = 0: ``acceleration`` (m/s²),
    with the ``name`` and the ``source`` (file, header) it came from."""

    acceleration: np.ndarray
    time_step: float
    name: str = "record"
    source: str = ""
    path: str = ""

    def __post_init__(self):
        a = np.asarray(self.acceleration, dtype=float)
        if a.ndim != 1 or a.size < 2:
            raise ValueError(f"record {self.name!r}: expected at least 2 samples, got {a.size}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"record {self.name!r}: sample {int(np.argmax(~np.isfinite(a)))} is not finite")
        if not (math.isfinite(self.time_step) and self.time_step > 0):
            raise ValueError(f"record {self.name!r}: time step must be > 0, got {self.time_step!r}")
        a.setflags(write=False)
        object.__setattr__(self, "acceleration", a)

    @property
    def duration(self) -> float:
        """(N − 1)·dt (s)."""
        return (self.acceleration.size - 1) * self.time_step

    @property
    def times(self) -> np.ndarray:
        return np.arange(self.acceleration.size) * self.time_step

    @property
    def nyquist(self) -> float:
        """1/(2 dt) (Hz)."""
        return 0.5 / self.time_step

    @property
    def peak(self) -> float:
        """The peak ground acceleration (m/s²)."""
        return float(np.max(np.abs(self.acceleration)))


def _unit_factor(where: str, units: str) -> float:
    key = str(units).strip().lower().replace(" ", "")
    if key not in UNITS:
        raise ValueError(f"{where} units: expected one of {', '.join(repr(u) for u in UNITS)}, got {units!r}")
    return UNITS[key]


def _read_text(path: Path) -> str:
    try:
        data = path.read_bytes()
    except OSError as e:
        raise ValueError(f"record file {str(path)!r}: {e.strerror}") from None
    if b"\x00" in data[:4096]:
        raise ValueError(f"record file {str(path)!r}: not a text file (it holds NUL bytes); a record is an .AT2 file or two columns of numbers")
    return data.decode("utf-8-sig", errors="replace")


_NPTS_DT = re.compile(r"NPTS\s*=\s*(\d+)\s*,?\s*DT\s*=\s*([-+0-9.EeDd]+)", re.IGNORECASE)
_OLD_NPTS_DT = re.compile(r"^\s*(\d+)\s+([-+0-9.EeDd]+)\s+NPTS", re.IGNORECASE)


def read_at2(path: str | Path, units: str | None = None) -> Record:
    """A PEER NGA ``.AT2`` file: four header lines (the third names the units, the fourth holds
    ``NPTS= N, DT= dt SEC``), then N accelerations. ``units`` overrides the header's (``"g"``,
    ``"m/s^2"``, ``"cm/s^2"``, …); a header that names none, and no ``units``, is an error, as is a
    file holding fewer or more values than NPTS."""
    path = Path(path)
    where = f"record file {str(path)!r}"
    lines = _read_text(path).splitlines()
    if len(lines) < 4:
        raise ValueError(f"{where}: an .AT2 file starts with 4 header lines, found {len(lines)} lines")
    match = _NPTS_DT.search(lines[3]) or _OLD_NPTS_DT.search(lines[3])
    if match is None:
        raise ValueError(f"{where} line 4: expected 'NPTS= <count>, DT= <step> SEC', got {lines[3].strip()!r}")
    count, step = int(match.group(1)), float(match.group(2).replace("D", "E").replace("d", "e"))
    if count < 2 or not (math.isfinite(step) and step > 0):
        raise ValueError(f"{where} line 4: NPTS must be >= 2 and DT > 0, got NPTS = {count}, DT = {step!r}")
    if units is None:
        header = lines[2].upper()
        if re.search(r"\bG\b|\(G\)", header):
            units = "g"
        elif "CM/S" in header or "CM/SEC" in header or "GAL" in header:
            units = "cm/s^2"
        elif "M/S" in header:
            units = "m/s^2"
        else:
            raise ValueError(f"{where} line 3: names no units ({lines[2].strip()!r}); give units = 'g' or 'm/s^2'")
    factor = _unit_factor(where, units)
    values = []
    for number, line in enumerate(lines[4:], start=5):
        for token in line.split():
            try:
                values.append(float(token.replace("D", "E").replace("d", "e")))
            except ValueError:
                raise ValueError(f"{where} line {number}: expected numbers, got {token!r}") from None
    if len(values) != count:
        what = "truncated?" if len(values) < count else "more values than the header says"
        raise ValueError(f"{where}: header says NPTS = {count}, the file holds {len(values)} values ({what})")
    name = path.stem
    return Record(np.asarray(values) * factor, step, name=name, source=f"{path.name}: {lines[0].strip()} / {lines[1].strip()}",
                  path=str(path))


def read_two_column(path: str | Path, units: str) -> Record:
    """A plain text file of (time (s), acceleration) rows, whitespace- or comma-separated, ``#``
    comments allowed; the times uniformly spaced. ``units``: the acceleration's (``"g"``,
    ``"m/s^2"``, ``"cm/s^2"``, …); it must be given, there is no header to read it from."""
    path = Path(path)
    where = f"record file {str(path)!r}"
    factor = _unit_factor(where, units)
    rows = []
    for number, line in enumerate(_read_text(path).splitlines(), start=1):
        text = line.split("#", 1)[0].replace(",", " ").split()
        if not text:
            continue
        if len(text) != 2:
            raise ValueError(f"{where} line {number}: expected two columns (time, acceleration), got {line.strip()!r}")
        try:
            rows.append((float(text[0]), float(text[1])))
        except ValueError:
            raise ValueError(f"{where} line {number}: expected two numbers, got {line.strip()!r}") from None
    if len(rows) < 2:
        raise ValueError(f"{where}: expected at least 2 rows of (time, acceleration), got {len(rows)}")
    t, a = np.asarray(rows).T
    steps = np.diff(t)
    typical = float(np.median(steps))  # a step that differs is measured against most steps, not a mean it has pulled
    bad = ~(np.abs(steps - typical) <= 1e-6 * abs(typical)) | (steps <= 0)
    if typical <= 0 or bad.any():
        i = int(np.argmax(bad)) if bad.any() else 0
        raise ValueError(f"{where}: times must be uniformly spaced and increasing; step {i + 1} (from {float(t[i]):g} s to "
                         f"{float(t[i + 1]):g} s) is {float(steps[i]):g} s where most steps are {typical:g} s")
    step = float(np.mean(steps))
    return Record(a * factor, step, name=path.stem, source=path.name, path=str(path))


def read_record(path: str | Path, units: str | None = None) -> Record:
    """:func:`read_at2` for a ``.AT2`` file, else :func:`read_two_column` (``units`` required)."""
    path = Path(path)
    if path.suffix.lower() == ".at2":
        return read_at2(path, units)
    if units is None:
        raise ValueError(f"record file {str(path)!r}: a two-column file needs units = 'g' or 'm/s^2'")
    return read_two_column(path, units)


def arias_intensity(record: Record) -> np.ndarray:
    """I(t) = π/(2g) ∫₀ᵗ a² dt (m/s) at every sample (trapezoidal)."""
    a2 = record.acceleration**2
    cumulative = np.concatenate([[0.0], np.cumsum(0.5 * (a2[1:] + a2[:-1]) * record.time_step)])
    return math.pi / (2 * GRAVITY) * cumulative


# The fewest samples a record's envelope is fitted to (three parameters, least squares on the
# Husid curve: fewer leaves the fit undetermined or exactly interpolating).
MIN_FIT_SAMPLES = 8


def _fit_envelope(record: Record) -> RiseHoldDecay:
    """The rise–hold–decay envelope whose normalised ∫₀ᵗ e² matches the record's normalised Arias
    intensity (Husid curve) in least squares, started from the 5 %–95 % significant duration."""
    from scipy.optimize import least_squares

    t = record.times
    husid = arias_intensity(record)
    if not husid[-1] > 0:
        raise ValueError(f"record {record.name!r}: every sample is zero; a record with no motion has no envelope to fit")
    if record.acceleration.size < MIN_FIT_SAMPLES:
        raise ValueError(f"record {record.name!r}: {record.acceleration.size} samples are too few to fit its envelope "
                         f"(three parameters); give at least {MIN_FIT_SAMPLES}")
    husid = husid / husid[-1]
    t5, t95 = np.interp([0.05, 0.95], husid, t)

    def curve(params):
        rise, hold, decay = np.exp(params)
        e2 = np.asarray(RiseHoldDecay(rise, hold, decay)(t)) ** 2
        c = np.concatenate([[0.0], np.cumsum(0.5 * (e2[1:] + e2[:-1]) * record.time_step)])
        return c / max(c[-1], 1e-300)

    start = np.log([max(t5, record.time_step), max(0.5 * (t95 - t5), record.time_step), max(0.25 * (t95 - t5), record.time_step)])
    fit = least_squares(lambda p: curve(p) - husid, start, method="lm")
    rise, hold, decay = np.exp(fit.x)
    return RiseHoldDecay(float(rise), float(hold), float(decay))


def record_excitation(record: Record, band, segment: float = 10.0) -> tuple[TableSpectrum, RiseHoldDecay]:
    """(spectrum, envelope) of the record as a uniformly modulated process (module docstring):
    the envelope fitted to the Arias intensity; G the Welch estimate (``scipy.signal.welch``,
    Hann segments of ``segment`` seconds, half overlapping) cut to the band and scaled so that
    ∫₀^∞e² dt·∫_band G df equals the record's energy inside the band (by its periodogram)."""
    from scipy.signal import welch

    fs = 1.0 / record.time_step
    nperseg = min(record.acceleration.size, max(8, int(round(segment * fs))))
    f, g = welch(record.acceleration, fs=fs, nperseg=nperseg, detrend="constant", scaling="density")
    lo, hi = float(band[0]), float(band[1])
    inside = (f >= lo) & (f <= hi)
    envelope = _fit_envelope(record)
    envelope_energy = float(envelope.energy())  # over all time: the process's energy is the record's
    # the record's energy inside the band, by its periodogram (Parseval)
    spectrum = np.fft.rfft(record.acceleration)
    freq = np.fft.rfftfreq(record.acceleration.size, record.time_step)
    weight = np.where((freq > 0) & (freq < fs / 2), 2.0, 1.0)
    keep = (freq >= lo) & (freq <= hi)
    band_energy = float(np.sum(weight[keep] * np.abs(spectrum[keep]) ** 2) * record.time_step / record.acceleration.size)
    g_band = np.where(inside, g, 0.0)
    area = float(np.trapezoid(g_band, f))
    if area <= 0 or envelope_energy <= 0:
        raise ValueError(f"record {record.name!r}: no energy inside band = {[lo, hi]!r}")
    scale = band_energy / envelope_energy / area
    return TableSpectrum(f, g_band * scale), envelope
