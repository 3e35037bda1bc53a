# expect: must hold a mapping; a str
just some words
