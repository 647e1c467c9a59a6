"""Behaviour (layer 2): the guidance step, the slot loop (the scenario runner) and the retuning contract."""
