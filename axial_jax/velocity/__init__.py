"""The insertion-velocity study (paper Figs. 10-12): deviation against velocity, its fit and optimum."""
