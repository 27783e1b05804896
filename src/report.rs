//! Output of a scoring run: CSV or JSON rows plus a summary, written atomically.
