"""Lifting-cylinder model of the paper: geometry (eqs. 13-15), force (eq. 11), pressure rate (eq. 12/21).

`chamber` and `cylinder` are the paper's model; `flow` (pump flow Q1 following a profile in
time) and `relief_valve` (a pressure-relief valve on the chamber) are variants of eq. (12)
for the swappable hydraulic FMUs. Standard library only: this code runs inside the FMUs.
"""
