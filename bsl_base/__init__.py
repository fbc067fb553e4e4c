"""Ground floor: the root error type, atomic writes and seeding.

Every other package may import these; this package imports no project code.
"""
