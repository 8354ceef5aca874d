"""The excitation: spectra and envelopes of the base acceleration, recorded motions, and the
stationary integrals over a spectrum (``docs/model.md`` § 12)."""

from ._envelopes import ENVELOPES as ENVELOPES, DifferenceOfExponentials as DifferenceOfExponentials
from ._envelopes import Envelope as Envelope, RiseHoldDecay as RiseHoldDecay, Stationary as Stationary
from ._envelopes import intensity as intensity
from ._records import GRAVITY as GRAVITY, UNITS as UNITS, Record as Record, arias_intensity as arias_intensity
from ._records import read_at2 as read_at2, read_record as read_record, read_two_column as read_two_column
from ._records import record_excitation as record_excitation
from ._spectra import SPECTRA as SPECTRA, CloughPenzien as CloughPenzien, KanaiTajimi as KanaiTajimi
from ._spectra import Spectrum as Spectrum, TableSpectrum as TableSpectrum, WhiteNoise as WhiteNoise
from ._stationary import resonant_input_power as resonant_input_power, spectral_nodes as spectral_nodes
from ._stationary import stationary_input_power as stationary_input_power
