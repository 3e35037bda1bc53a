# expect: must hold a mapping; empty file
