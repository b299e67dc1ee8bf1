"""What a person reads or takes away: the experiment report (:mod:`.experiment`)."""
