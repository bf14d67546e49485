"""``morphquad bench`` and its sections (offline loop, SITL process, Zenoh state bus)."""

Row = tuple[str, str, str]  #: (figure, value, note), one printed line of a section
#: Figures that ``--json`` reports as numbers, filled by the sections as they measure.
Figures = dict[str, float]
