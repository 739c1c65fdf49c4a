"""Lightning wiring: the module, callbacks, atomic checkpoint I/O."""
