"""What every figure of enoto shares: where its legend goes."""


def legend_outside(ax, fontsize: int = 7):
    """The legend to the right of the axes, its upper left corner at their upper right corner, so
    that it never covers a curve (a column per 16 entries); saved with ``bbox_inches="tight"``."""
    ncol = 1 + (len(ax.get_legend_handles_labels()[1]) - 1) // 16
    return ax.legend(fontsize=fontsize, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0, ncol=ncol)
