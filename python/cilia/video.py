"""From video to curvatures: the public names of :mod:`cilia.vision`, under the name the
pipeline has always had (``cilia.video.extract`` and friends). See :mod:`cilia.vision`."""

from cilia.vision import *  # noqa: F403
from cilia.vision import __all__  # noqa: F401
