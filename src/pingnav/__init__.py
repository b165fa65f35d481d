"""pingnav: personalized instruction generation for blind walkers in buildings.

An implementation of PING (Ohn-Bar, Kitani, Asakawa, "Personalized Dynamics Models for
Adaptive Assistive Navigation Systems", CoRL 2018). Headings are radians,
counter-clockwise from +x; distances are metres; times are seconds.
"""

from pingnav.errors import PingnavError

__version__ = "0.1.0"
__all__ = ["PingnavError", "__version__"]
