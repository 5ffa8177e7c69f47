"""salvo: time-coordinated multi-UAS missions — plan, export to MAVLink, verify in simulation."""

__version__ = "0.1.0"
