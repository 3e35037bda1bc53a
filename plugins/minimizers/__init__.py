"""minimizers"""
