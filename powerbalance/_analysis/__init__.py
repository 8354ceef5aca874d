"""What a user runs on a scene: one solve (``_simulate``), derivatives of the work
(``_sensitivity``), the choice of an infill (``_design``) and the comparison with the direct
ensembles (``_validate``)."""
