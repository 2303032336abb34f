"""groundstation: a team of quadcopters carrying one cable-suspended payload (Han et al., 2022)."""

__version__ = "0.1.0"
