"""qpcastle: motion and perception for a ceiling-mounted UR5 building block castles in MuJoCo."""

__version__ = "0.1.0"
