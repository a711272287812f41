"""FireWire (IEEE 1394 IIDC/DCAM) cameras through libdc1394: the ``dc1394:`` source and its listing.

Importing this package does not load libdc1394; the first camera opened or listed does.
"""

from labnode.firewire.listing import FirewireCamera, FirewireListing, list_firewire_cameras
from labnode.firewire.source import BUSES, Dc1394ConfigError, Dc1394Source

__all__ = ["BUSES", "Dc1394ConfigError", "Dc1394Source", "FirewireCamera", "FirewireListing",
           "list_firewire_cameras"]
