"""crtube: co-simulation of a safe prescribed-time RL controller with a continuum-robot plant FMU.

The code lives in subpackages: :mod:`crtube.fmu` (the plant FMU, its build and loader),
:mod:`crtube.controller` (the closed loop), :mod:`crtube.campaigns` and :mod:`crtube.cli`.
"""

from pathlib import Path as _Path

__version__ = "0.1.0"

# Installed, the subpackages sit inside this folder. In a source checkout they sit beside it
# (fmu/, controller/, ...), and Python started in the checkout finds this folder first: let it
# find them there too, so `python -m crtube.cli` works from the checkout as well.
_here = _Path(__file__).resolve().parent
if not (_here / "fmu").is_dir() and (_here.parent / "fmu" / "build.py").is_file():
    __path__.append(str(_here.parent))
