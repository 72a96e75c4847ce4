"""The learned networks of pickfirst, in torch, defined here (no torchvision).

`resnet`: ResNet-18/34/50/101 trunks whose parameter names are torchvision's, so an
ImageNet state_dict saved elsewhere loads as a file. `affordance`: the paper's suction
FCN and 16-rotation grasp FCN on those trunks. `matching`: the paper's
cross-domain matching networks (two streams, guided embedding, multi-anchor switch,
auxiliary classification) and their losses.
"""
