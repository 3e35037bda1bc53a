"""enumerators"""
