"""Controllers: flatness references (33), linearisation (8), the LMI problem (31),
Algorithm 1, and the comparison controller (34)–(35)."""
