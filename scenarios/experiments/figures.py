"""placeholder"""
def experiment_figures(table, out):
    return {}
