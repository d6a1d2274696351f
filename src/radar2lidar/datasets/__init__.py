"""Dataset readers, one per file, behind one factory (`datasets.factory.open_dataset`).

Nothing is imported here, so importing one reader does not load the others.
"""
