# Generator parameters of the sim place 'urban' (see sim/places.py).
size: 60.0        # m, side of the square place (the paper's places are a few hundred metres across)
density: 1.0      # multiplies the counts of scattered things
landmarks: 5      # unique landmark objects
facades: uniform  # varied: every building its own facade, doors and shop signs (see the README)
