"""Recognition by example: frozen networks' features of labelled reference objects, matched to queries."""
