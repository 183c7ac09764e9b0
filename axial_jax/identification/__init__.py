"""Identification of the tissue's parameters from recordings: what is asked (``config``), the search
(``driver``), what comes back (``result``), what the data say about it (``diagnostics``), the gradient polish
after the swarm (``polish``), joint fits, detection from the recordings, validation, the fitness landscape."""
