"""Pure numerics of identification and prediction: no I/O, no plotting, no zenoh."""
