"""Deliverables a person opens: report.html with its charts and WebGL viewer, and IFC with the
components and the georeference."""
