"""heapflow.heap"""
