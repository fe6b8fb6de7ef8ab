"""The teaching interaction: the pure state machine (``machine``) and the terminal front end (``keyboard``);
``service`` wires them to the bus."""
