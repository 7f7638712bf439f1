"""``dexcraft report``: every evaluation under an experiments folder turned into the paper's tables and plots."""
