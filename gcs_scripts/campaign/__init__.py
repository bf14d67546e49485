"""Monte Carlo campaigns: many offline flights under drawn parameters, on Dask (ground side)."""
