# OmniSafe 0.5's benchmark protocol for the Lagrangian methods (cost limit 25 and its multiplier settings,
# preset_values/<algorithm>_omnisafe.yaml and constraint_values/<algorithm>_<constraint>_omnisafe.yaml);
# the networks and the rest stay the paper preset's. docs/objectives.md, "The OmniSafe protocol".
