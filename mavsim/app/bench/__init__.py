"""The ``mavsim bench ...`` benchmarks, a module per benchmark."""
