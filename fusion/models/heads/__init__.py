"""Detection heads over the decoded BEV map."""
