"""Plane 4-DOF multibody model of the TMM-3M chassis and bridge-span block, eqs. (17)-(20).

Standard library only: this code runs inside the FMUs.
"""
