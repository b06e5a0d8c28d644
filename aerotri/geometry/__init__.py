"""One geometry core: each formula of photogrammetric geometry once, batched numpy.

The bottom layer beside the data model: it imports numpy and scipy only, and every stage
package (relative orientation, model formation, chaining, the adjustment, design,
simulation, exchange) takes its formulas from here.

* :mod:`.rotations`: rotation matrices in every parameterisation used (omega-phi-kappa,
  the method's alpha-omega-kappa, roll-pitch-heading, rotation vectors, quaternions,
  the nearest rotation);
* :mod:`.collinearity`: the collinearity projection and its analytic Jacobians;
* :mod:`.similarity`: the 7-parameter similarity (Umeyama's closed form, the robust
  weighted Gauss-Newton fit of k problems at once);
* :mod:`.robust`: the robust scale (MAD), Huber's weight, sigma0.

Units: image coordinates in mm (reduced to the principal point, the ray of (x, y) is
(x, y, -f)), ground coordinates in metres, angles in radians (``docs/conventions.md``).
A single case is a batch of one.
"""
