"""Small hand-made worlds shared by tests."""

from sim.layout import Layout, Material


def open_layout(size=20.0):
    """An empty square place for physics tests: ground and the boundary walls only."""
    layout = Layout(place="test", seed=0, size=size, ground="ground")
    layout.add_material(Material("ground", (0.4, 0.5, 0.3, 1.0)))
    layout.add_material(Material("wall", (0.5, 0.5, 0.5, 1.0)))
    layout.add_material(Material("grass", (0.3, 0.6, 0.2, 1.0), tint="foliage"))
    return layout
