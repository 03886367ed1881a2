"""Physical bounds and size caps of a scene and its inputs: what no real Argoverse file comes near.

A finite but absurd value (an X of ``1e300``, a heading of 1e6 rad, a 200,000-row scenario) would
otherwise pass every type check and surface later as a NaN metric, a NaN loss or gigabytes of
edges. The readers refuse it where it is read, naming the file, the row and the value. Every
bound sits far above the maxima measured on the real scenes of the test pack (docs/reliability-
limits.md gives the command): at least five times above, and for coordinates twenty.

======================  ===========  ==============================================================
bound                   value        measured maximum (AV1: 3,197 scenes; AV2: 4 scenarios)
======================  ===========  ==============================================================
city coordinate |x|,|y| 100,000 m    AV1 4,770 m; AV2 3,956 m
step-to-step jump       100 m        AV1 18.1 m (steps up to 0.5 s apart); AV2 2.05 m
speed |v| (AV2)         150 m/s      15.7 m/s
heading |h| (AV2)       2 pi rad     3.09 rad (below pi)
tracks per scenario     1,000        AV1 183; AV2 73
rows per scenario       1,000 x T    AV1 2,717 (T = 50); AV2 3,210 (T = 110)
lane segments per scene 20,000       AV1 2,817; AV2 1,571
lanes per AV2 map       10,000       134
lanes per AV1 city map  200,000      12,574 (MIA, the official map's lane count)
======================  ===========  ==============================================================

File sizes are in the readers next to the files they cap (``MAX_CSV_BYTES`` and the map readers'
``MAX_*_BYTES``), all checked by ``stat`` before the file is read.
"""

from __future__ import annotations

import math

MAX_CITY_COORD = 100_000.0  # m, |x| and |y| in the city frame
MAX_STEP_JUMP = 100.0  # m between two consecutive steps of one track (1,000 m/s at 10 Hz)
MAX_SPEED = 150.0  # m/s, |velocity| of an AV2 track state
MAX_HEADING = 2 * math.pi  # rad, |heading| of an AV2 track state
MAX_TRACKS = 1_000  # tracks (actors) per scenario, and actors per scene
MAX_LANE_SEGMENTS = 20_000  # lane segments per framed scene
MAX_AV2_MAP_LANES = 10_000  # lane segments per AV2 scenario map
MAX_CITY_MAP_LANES = 200_000  # lanes per Argoverse 1 city map


def max_rows(num_steps: int) -> int:
    """The most rows a scenario file may hold: one per (track, step) for :data:`MAX_TRACKS` tracks."""
    return MAX_TRACKS * num_steps
