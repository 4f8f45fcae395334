"""leo-tutorial: Learning from Expert Observations for block construction from pixels.

Importing the package registers the Gymnasium environments
``leo_tutorial/BS-v0``, ``leo_tutorial/HB1-v0`` ... ``leo_tutorial/HB4-v0``.
"""
__version__ = "0.1.0"

from leo_tutorial import env  # noqa: F401  (registers the Gymnasium ids)
