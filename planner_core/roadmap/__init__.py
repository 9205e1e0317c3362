"""The first spline's route: boundary samples, Voronoi graph, homotopy classes, via points."""
