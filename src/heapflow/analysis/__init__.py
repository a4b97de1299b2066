"""heapflow.analysis"""
