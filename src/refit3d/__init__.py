"""refit3d: put broken objects back together from 3-D scans of their fragments.

The method follows Nie, Zhang & Che, *3D irregular fragment reassembly in reverse
engineering*: boundary points by the tangent-plane projection test (2.1.1), ordered
contours (2.1.2), closed cubic B-spline / NURBS curves with Hartley-Judd knots
(eq 8-13), LCS matching of curvature-torsion strings (2.2, eq 14-15), rigid stitching.
"""

from refit3d.errors import InputError

__version__ = "0.1.0"
__all__ = ["InputError", "__version__"]
