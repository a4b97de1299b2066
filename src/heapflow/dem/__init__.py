"""heapflow.dem"""
