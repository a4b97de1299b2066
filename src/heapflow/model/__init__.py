"""heapflow.model"""
