"""What a run directory says: the paper's eq. (84) metrics, its figures, Tables 5 and 6, and
``morphquad report``."""
