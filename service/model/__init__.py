"""Pure numerics of the aeroelastic model: no I/O, no plotting, no zenoh."""
