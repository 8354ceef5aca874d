"""Brute-force time histories of the row of oscillators, to validate the power balance.

Each oscillator r is a single degree of freedom on its own base, written in its displacement uᵣ
relative to that base (positive towards oscillator r+1, i.e. to the right; oscillator r stands
to the left of r+1):

    mᵣüᵣ + cᵣu̇ᵣ + kᵣuᵣ + Fᵣ₋₁ − Fᵣ = −mᵣaᵣ(t),      (Fᵣ: the force in contact r, ≥ 0 pushes apart)

with the base acceleration aᵣ of :mod:`powerbalance._direct._ground_motion` (eq. 2's spectrum, delayed
by eq. 66's travel time). Internal damping is viscous, cᵣ = ηᵣkᵣ/ωᵣ, the hysteretic loss
factor ηᵣ (eq. 3a) matched at resonance. Contact r is closed while the penetration

    δᵣ = uᵣ − uᵣ₊₁ − Δᵣ > 0         (``displacements="relative"``, the energy model's reading)
    δᵣ = (uᵣ + x_g,r) − (uᵣ₊₁ + x_g,r₊₁) − Δᵣ > 0   (``"absolute"``: the bases move differently)

and then carries a Kelvin–Voigt force Fᵣ = k_c δ + c_c δ̇, cut at zero (``contact_law=
"no_tension"``, the default) or not (``"viscoelastic_gap"``, OpenSees' ViscoelasticGap, which
pulls near the end of a contact). The contact dashpot is c_c = η_c k_c/ω̂_i with ω̂_i the
contact frequency of eq. (38a), the contact loss factor matched at the frequency of the pair in
contact. Integration: Newmark's average acceleration, split (:mod:`._kernel`, the default:
each oscillator's spring and damper implicit in closed form, the contact forces once a step at
the predicted state, compiled with Numba) or fully implicit (:func:`solvers.newmark.solve_newmark`,
``integrator="newmark"``); both book the work of every force.

Onset of contact. The Kelvin–Voigt force jumps from 0 to c_c δ̇ as δ crosses 0. The implicit
step then has no solution when the contact begins in the last fraction ≈ c_c dt/(4m_i) of a step
(3 % at the reference's default step; OpenSees' Newton iteration fails there). The dashpot force
is therefore capped, c_c δ̇ → min(c_c δ̇, k_s δ), by a spring of stiffness k_s = m_i/dt²
(:func:`onset_stiffness`, about 68 k_c on the reference): the force is then continuous, every step
has a solution, the fixed-point iteration contracts by at most ≈ 1/4 per iteration, and the cap
acts only while δ < c_c δ̇ dt²/m_i, within the first step of a contact. It vanishes as dt → 0.
The split step keeps it (it would not need it) so that both integrators integrate one law.

Books. With E = Σᵣ(½mᵣu̇ᵣ² + ½kᵣuᵣ²) (eq. 1's oscillator energies),

    W_in + W_ci = ΔE + W_int + W_c

to round-off, for every realisation: W_in the work of the base force −mᵣaᵣ on u̇ᵣ, W_int the
work taken by the dampers, W_c = ∫Fᵣ dδᵣ all the work taken by contact r (spring and dashpot
together; where the no-tension cut leaves spring energy in a contact that opens, that energy is
in it too), W_ci = ∫Fᵣ d(x_g,r − x_g,r₊₁) the work the differential base motion does through
the contact (zero for ``"relative"``). The model's collision work (docs/model.md § 4.4) is the
contact's share cᵣ of the collision loss; compare it with W_c, and the model's internal work
with W_int (which includes the oscillators' damping during contact).

The model's Eᵣ is a cycle average; the instantaneous Eᵣ = ½mᵣu̇ᵣ² + ½kᵣuᵣ² of a lightly damped
oscillator changes little over a cycle, and the two agree in the ensemble mean (out of contact,
E → P/(ηω) = (mG/4)/(ηω) for both).
"""

from .._relations._contact import contact_damping as contact_damping
from .._relations._contact import contact_damping_ratio as contact_damping_ratio
from .._relations._contact import contact_frequency as contact_frequency
from ._constants import CONTACT_LAWS as CONTACT_LAWS, DISPLACEMENTS as DISPLACEMENTS
from ._constants import damping_coefficient as damping_coefficient, dashpot_contact_time as dashpot_contact_time
from ._constants import dashpot_restitution as dashpot_restitution, default_time_step as default_time_step
from ._constants import onset_stiffness as onset_stiffness, time_grid as time_grid
from ._contact_law import contact_force as contact_force
from ._model import DirectModel as DirectModel
from ._result import DirectResult as DirectResult, mean_and_ci as mean_and_ci
from ._simulate import simulate_direct as simulate_direct
from ._statistics import ContactStatistics as ContactStatistics

__all__ = [
    "CONTACT_LAWS",
    "DISPLACEMENTS",
    "ContactStatistics",
    "DirectModel",
    "DirectResult",
    "contact_damping",
    "contact_damping_ratio",
    "contact_force",
    "contact_frequency",
    "damping_coefficient",
    "dashpot_contact_time",
    "dashpot_restitution",
    "default_time_step",
    "mean_and_ci",
    "onset_stiffness",
    "simulate_direct",
    "time_grid",
]
