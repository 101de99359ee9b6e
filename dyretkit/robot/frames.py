"""The coordinate frames every log, live topic and URDF names (REP 105): `world` (the simulator's fixed
frame), `odom` (the state estimate's), `base_link` (the chassis: x forward, y left, z up). The MJCF's root
body stays `base` (renaming it would change the model hash every library is tied to); the URDF, `/tf` and
every header call it `base_link`."""

WORLD = "world"
ODOM = "odom"
BASE_LINK = "base_link"
