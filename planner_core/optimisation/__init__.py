"""The spline, its cost F = g1*T + g2*R + g3*L + g4*A, and the iterative optimiser."""
