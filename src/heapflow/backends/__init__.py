"""heapflow.backends"""
