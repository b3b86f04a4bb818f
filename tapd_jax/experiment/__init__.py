"""What a run is: its configuration, the methods (each a schedule of phases) and the files it
writes."""
