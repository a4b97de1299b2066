"""heapflow.report"""
