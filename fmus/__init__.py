"""The FMI 2.0 co-simulation FMUs (pythonfmu) of the frame lift: `Mechanics` and `Hydraulics`,
and the swappable hydraulic variants `HydraulicsVariableFlow`, `HydraulicsReliefValve` and
`HydraulicsCounterbalance`.

`rk`, `base` and the `*_slave` / `hydraulics_*` modules travel inside the FMUs and import only
the standard library, pythonfmu and the model packages (relatively). `build` builds the FMUs
and runs only in the developer's or user's Python (it needs pythonfmu's builder).
"""
