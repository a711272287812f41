"""What the tests share, one definition each: free loopback ports and endpoints (`net`), waiting
until a condition holds (`wait`), starting and reaping node and head processes (`processes`), and
the two tiers with the guard of the fast one (`tiers`, `isolation`)."""
