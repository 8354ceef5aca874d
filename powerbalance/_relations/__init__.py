"""The relations both power-balance models and the direct simulator share: one oscillator
(``_oscillator``), a pair of neighbours (``_pair``), one collision of the paper (``_collision``),
the difference energy (``_energy``), the Kelvin–Voigt contact (``_contact``) and the smooth
regularisations (``_smooth``)."""
