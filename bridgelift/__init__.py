"""bridgelift: FMI 2.0 co-simulation of the TMM-3M heavy mechanized bridge frame lift.

This package must import only the Python standard library: it travels, with
`bridgelift.mechanics`, `bridgelift.hydraulics` and `bridgelift.fmus`, inside the
FMUs' resources.
"""

__version__ = "0.1.0"
