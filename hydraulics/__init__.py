"""Lifting-cylinder model of the paper: geometry (eqs. 13-15), force (eq. 11), pressure rate (eq. 12/21).

Standard library only: this code runs inside the FMUs.
"""
