"""The root error, re-exported from :mod:`crowdnav_base.errors` (where it lives, under every
package): ``crowdnav.errors.CrowdNavError`` stays the documented name."""

from __future__ import annotations

from crowdnav_base.errors import CrowdNavError

__all__ = ["CrowdNavError"]
