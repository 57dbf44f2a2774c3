"""The neural retasking network for orphaned tasks: see issue 4. Empty for now."""
