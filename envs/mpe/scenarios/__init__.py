"""The MPE2 scenarios, one module each."""
