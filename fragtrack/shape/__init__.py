"""Fragment shape from two views: visual hull, volume bound and estimate, mass.

- :mod:`fragtrack.shape.hull`: viewing cones of the contours (manifold3d), intersected over
  the frames of a track → closed mesh, volume bound and its pixel band.
- :mod:`fragtrack.shape.prior`: the calibrated shape prior of true volume / hull volume.
- :mod:`fragtrack.shape.volume`: corrected estimate with a 90 % interval, mass, descriptors.
- :mod:`fragtrack.shape.silhouette`: silhouette contours of a known mesh (ground truth).
- :mod:`fragtrack.shape.metrics`: volume IoU and Chamfer distance of two meshes.
"""

from fragtrack.shape.hull import HullResult, fragment_hull, two_view_hull
from fragtrack.shape.prior import ShapePrior, shipped_prior
from fragtrack.shape.volume import VolumeEstimate, estimate_volume, fragment_properties

__all__ = [
    "HullResult",
    "ShapePrior",
    "VolumeEstimate",
    "estimate_volume",
    "fragment_hull",
    "fragment_properties",
    "shipped_prior",
    "two_view_hull",
]
