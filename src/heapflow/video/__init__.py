"""heapflow.video"""
