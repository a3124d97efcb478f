"""cilia: a robotic brain for soft pneumatic artificial cilia."""
