"""How poses are recovered: GPDM, OLS back-mapping, GIDRM, manifold Boltzmann optimisation, trackers, metrics."""
