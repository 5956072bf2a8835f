"""Identification (functional core): geometric (circles → axes → DH), least squares (mocap and
closed chain), PSO baseline, identifiability and validation. Arrays in, arrays out."""
