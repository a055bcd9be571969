# One folder and one executable per process (colon3r_add_service); they arrive with the
# transport library (ingest, teacher, reliability, student, gate, mapper).
