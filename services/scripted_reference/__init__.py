"""The scripted H-LIP reference: walking without a pilot (tests, demos, the controller's
studies). It plays the reference service's part: same keys, same Health name."""
