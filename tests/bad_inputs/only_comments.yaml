# expect: must hold a mapping; empty file
# nothing here
