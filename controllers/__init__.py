"""The paper's defensive control logic as pure numpy: density, coverage, ellipsoidal CBF, pairing."""
