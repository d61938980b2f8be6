"""Lifting-cylinder model of the paper: geometry (eqs. 13-15), force (eq. 11), pressure rate (eq. 12/21).

`chamber` and `cylinder` are the paper's model; `flow` (pump flow Q1 following a profile in
time) and `relief_valve` (a pressure-relief valve on the chamber) are variants of eq. (12)
for the swappable hydraulic FMUs; `counterbalance` (two chambers and a load-holding valve)
has `end_stop`'s end stops at both ends of the stroke. Standard library only: this code runs inside the FMUs.
"""
