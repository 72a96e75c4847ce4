"""The learned networks of pickfirst, in torch, defined here (no torchvision).

`resnet`: ResNet-18/34/50 trunks whose parameter names are torchvision's, so an
ImageNet state_dict saved elsewhere loads as a file. `matching`: the paper's
cross-domain matching networks (two streams, guided embedding, multi-anchor switch,
auxiliary classification) and their losses.
"""
