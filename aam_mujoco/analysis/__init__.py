"""Analysis (layer 0): flight metrics from recorded series and statistics over seeds."""
