"""Contact geometry functors (YADE's Ig2 family), one per shape pair, vectorised over pairs."""
from refdem.geometry.box_sphere import BoxSphereGeometry
from refdem.geometry.scgeom import ContactGeometry
from refdem.geometry.sphere_sphere import SphereSphereGeometry

__all__ = ["BoxSphereGeometry", "ContactGeometry", "SphereSphereGeometry"]
