"""Plan text: the three-part plan, lenient parsing, cleaning, fusion, the shared prompt and instruction grammar."""
