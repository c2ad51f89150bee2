"""ppgail: co-evolutionary GAIL for predator-prey fish collectives."""
from ppgail.env_setup import configure_environment as _configure_environment

_configure_environment()
__version__ = "0.1.0"
