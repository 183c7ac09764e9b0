"""Outputs: result directories written whole, output paths checked first, figures, the HTML report."""
