"""The paper's defensive control logic as pure numpy.

Density, Voronoi coverage, ellipsoidal CBF, pass-cut pairing and Alg. 4.
"""
