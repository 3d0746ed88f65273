# must be rejected by the safe loader and never run
name: !!python/object/apply:os.system ["touch MAVSIM_PWNED_MARKER"]
